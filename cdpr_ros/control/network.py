"""A policy's deterministic actor as numpy matrix products (float32), with its output head.

This is the whole inference path of a policy: Linear layers with optional tanh/ReLU, then the
head that ``predict(deterministic=True)`` applies (``clip`` to a Box for PPO/TRPO, ``squash``:
un-scaling a tanh output to the Box for TD3/DDPG, ``argmax`` per action of a MultiDiscrete
space). It needs numpy only: no torch, no SB3, nothing unpickled.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

ACTIVATIONS: tuple[str | None, ...] = (None, "tanh", "relu")
HEADS: tuple[str, ...] = ("clip", "squash", "argmax")


class NetworkError(ValueError):
    """Weights or head that do not make a usable network (says which part is wrong)."""


class PolicyNetwork:
    """``x -> head(act_n(... act_0(x W_0 + b_0) ... W_n + b_n))`` in float32.

    ``low``/``high``: the Box bounds (``clip``/``squash``); ``nvec``: levels per action
    (``argmax``). Every array is checked: float32 where it is a weight, finite, chained shapes.
    """

    def __init__(self, layers: Sequence[tuple[np.ndarray, np.ndarray]],
                 activations: Sequence[str | None], head: str, *,
                 low: np.ndarray | None = None, high: np.ndarray | None = None,
                 nvec: np.ndarray | None = None) -> None:
        if not layers:
            raise NetworkError("a network needs at least one layer")
        if len(activations) != len(layers):
            raise NetworkError(f"{len(layers)} layers but {len(activations)} activations")
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        width: int | None = None
        for i, (w, b) in enumerate(layers):
            w, b = np.asarray(w), np.asarray(b)
            if w.dtype != np.float32 or b.dtype != np.float32:
                raise NetworkError(f"layer {i}: weights must be float32, got {w.dtype}/{b.dtype}")
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise NetworkError(f"layer {i}: weight {w.shape} and bias {b.shape} do not "
                                   f"make a (in, out) layer")
            if width is not None and w.shape[0] != width:
                raise NetworkError(f"layer {i} takes {w.shape[0]} inputs, the layer before "
                                   f"gives {width}")
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise NetworkError(f"layer {i}: non-finite weights")
            width = int(w.shape[1])
            self.layers.append((w, b))
        for i, act in enumerate(activations):
            if act not in ACTIVATIONS:
                raise NetworkError(f"layer {i}: unknown activation {act!r}; expected one of "
                                   f"{ACTIVATIONS}")
        self.activations: list[str | None] = list(activations)
        if head not in HEADS:
            raise NetworkError(f"unknown head {head!r}; expected one of {HEADS}")
        self.head = head
        self.squash = head == "squash"
        self.discrete: np.ndarray | None = None  # levels per action of a MultiDiscrete space
        self.low = self.high = np.zeros(0, dtype=np.float32)  # bounds of a Box space
        if head == "argmax":
            if nvec is None:
                raise NetworkError("an argmax head needs nvec (levels per action)")
            levels = np.asarray(nvec, dtype=np.int64)
            if levels.ndim != 1 or np.any(levels < 1) or int(levels.sum()) != width:
                raise NetworkError(f"nvec {levels.tolist()} does not split {width} outputs")
            self.discrete = levels
        else:
            if low is None or high is None:
                raise NetworkError(f"a {head} head needs the Box bounds low and high")
            lo, hi = np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32)
            if lo.shape != (width,) or hi.shape != (width,):
                raise NetworkError(f"bounds of shape {lo.shape}/{hi.shape} for {width} outputs")
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
                raise NetworkError("Box bounds must be finite with low <= high")
            self.low, self.high = lo, hi

    @property
    def input_dim(self) -> int:
        return int(self.layers[0][0].shape[0])

    @property
    def action_dim(self) -> int:
        if self.discrete is not None:
            return int(self.discrete.size)
        return int(self.low.size)

    def single(self, obs: np.ndarray, clip: bool = True) -> np.ndarray:
        """``self(obs)`` for one observation (1-D float32), into buffers kept between calls
        (no allocation but the result; the same float32 products, so the same bits: a
        controller's per-command path; ``np.dot`` into the buffer costs 0.9 us a layer where
        ``np.matmul`` costs 1.4). Not for two threads at once. ``clip=False`` (a Box policy
        without squashing): the last layer's buffer as it is, to be clipped to
        ``low``/``high`` by the caller before the next call."""
        buffers = self.__dict__.get("_buffers")
        if buffers is None:
            buffers = self.__dict__["_buffers"] = [np.empty(w.shape[1], dtype=np.float32)
                                                   for w, _ in self.layers]
        x = obs
        for (w, b), act, out in zip(self.layers, self.activations, buffers, strict=True):
            np.dot(x, w, out=out)
            np.add(out, b, out=out)
            if act == "tanh":
                np.tanh(out, out=out)
            elif act == "relu":
                np.maximum(out, 0.0, out=out)
            x = out
        if self.discrete is not None or self.squash:
            return self._head(x.copy())
        return np.clip(x, self.low, self.high) if clip else x

    def _head(self, x: np.ndarray) -> np.ndarray:
        if self.discrete is not None:
            splits = np.split(x, np.cumsum(self.discrete)[:-1], axis=-1)
            return np.stack([s.argmax(axis=-1) for s in splits], axis=-1)
        if self.squash:  # TD3 / DDPG actors end in tanh; predict() un-scales to the space
            return self.low + 0.5 * (x + 1.0) * (self.high - self.low)
        return np.clip(x, self.low, self.high)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for (w, b), act in zip(self.layers, self.activations, strict=True):
            x = x @ w + b
            if act == "tanh":
                x = np.tanh(x)
            elif act == "relu":
                x = np.maximum(x, 0.0)
        return self._head(x)
