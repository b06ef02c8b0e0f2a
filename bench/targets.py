"""The speed targets, defined once: what is measured, the bound, and where the measurement is.

``bench/__main__.py`` writes its tables' target column from :data:`TARGETS`, and
``tools/speed_readme.py`` computes every "met / not met" from :func:`measure` against them. A
measurement is found in a results file by a path of keys: a ``str`` is a dict key,
:func:`pick` (``pick(controller="pid")``) the one list item with those fields; with
:attr:`Target.reduce` the path leads to a dict or list of items, and the measurement is the max
(min) of each item's :attr:`Target.then` key over the items that pass :attr:`Target.where`. A
file without a key on the path is an error naming file and key.
"""

from __future__ import annotations

import json
import operator
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parents[1] / "results"

Step = str | tuple[tuple[str, Any], ...]
OPS: dict[str, Callable[[Any, Any], bool]] = {"<=": operator.le, ">=": operator.ge,
                                              "==": operator.eq}
SYMBOL = {"<=": "≤", ">=": "≥", "==": "="}


class ResultsKeyError(KeyError):
    """A results file lacks a key that a target or a generated text needs."""

    def __str__(self) -> str:
        return str(self.args[0])


def pick(**fields: Any) -> tuple[tuple[str, Any], ...]:
    """A path step: the one list item with these field values."""
    return tuple(fields.items())


def describe(path: tuple[Step, ...]) -> str:
    """``rates[rate_hz=100.0].product`` for a path of steps."""
    out = ""
    for step in path:
        if isinstance(step, tuple):
            out += "[" + ", ".join(f"{k}={v!r}" for k, v in step) + "]"
        else:
            out += f".{step}" if out else step
    return out


def lookup(data: Any, path: tuple[Step, ...], file: str) -> Any:
    """The value at ``path`` in ``data`` (read from ``file``); ResultsKeyError if it has none."""
    value = data
    for i, step in enumerate(path):
        where = describe(path[:i + 1])
        if isinstance(step, tuple):
            if not isinstance(value, list):
                raise ResultsKeyError(f"results/{file}: {describe(path[:i])} is not a list")
            found = [item for item in value if isinstance(item, dict)
                     and all(k in item and item[k] == v for k, v in step)]
            if len(found) != 1:
                raise ResultsKeyError(f"results/{file}: {len(found)} items at {where} "
                                      "(one wanted)")
            value = found[0]
        elif not isinstance(value, dict) or step not in value:
            raise ResultsKeyError(f"results/{file}: no key {where!r}")
        else:
            value = value[step]
    return value


@dataclass(frozen=True)
class Target:
    """One speed target: ``measured`` (in ``unit``) ``op`` ``bound``."""

    name: str
    what: str
    file: str  # in results/
    path: tuple[Step, ...]  # to the measurement, or with ``reduce`` to its items
    op: str  # "<=" or ">="
    bound: float
    unit: str
    reduce: str | None = None  # "max" or "min" over the items at ``path``
    then: tuple[Step, ...] = ()  # the key in each item
    where: tuple[tuple[tuple[Step, ...], str, Any], ...] = ()  # (key, op, value) per item

    def text(self, scale: float = 1.0, unit: str | None = None, fmt: str = "g") -> str:
        """``≤ 20 µs``; ``scale``/``unit`` to show the bound in another unit (e.g. %)."""
        if self.unit == "x" and unit is None:  # a ratio: ≤ x1.2
            return f"{SYMBOL[self.op]} x{self.bound * scale:{fmt}}"
        return f"{SYMBOL[self.op]} {self.bound * scale:{fmt}} {self.unit if unit is None else unit}"


def measure(target: Target, data: Any) -> float | None:
    """The measurement of ``target`` in ``data`` (its file's JSON); None: ``reduce`` found no
    item passing ``where``."""
    if target.reduce is None:
        return float(lookup(data, target.path, target.file))
    items = lookup(data, target.path, target.file)
    values = list(items.values()) if isinstance(items, dict) else list(items)
    keep = [v for v in values
            if all(OPS[op](lookup(v, key, target.file), x) for key, op, x in target.where)]
    numbers = [float(lookup(v, target.then, target.file)) for v in keep]
    if not numbers:
        return None
    return max(numbers) if target.reduce == "max" else min(numbers)


def met(target: Target, value: float | None) -> bool:
    """Whether ``value`` meets ``target`` (None, no measurement: not met)."""
    return value is not None and OPS[target.op](value, target.bound)


FINE_4096 = pick(plant="fine", n=4096)  # the env table's row with a target
LOOP_1KHZ = Target("loop_1khz_rate", "the best loop variant's commands per second at 1 kHz",
                   "loop.json", ("rates", pick(rate_hz=1000.0), "product"), ">=", 990.0, "Hz",
                   reduce="max", then=("achieved_rate_hz",))
TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("pid_p50", "PID compute per command, p50", "bench.json",
           ("controllers", pick(controller="pid"), "p50_us"), "<=", 20.0, "µs"),
    Target("trpo_p50", "the trpo policy's compute per command, p50", "bench.json",
           ("controllers", pick(controller="trpo"), "p50_us"), "<=", 15.0, "µs"),
    Target("ppo_track_p50", "the ppo_track policy's compute per command, p50", "bench.json",
           ("controllers", pick(controller="ppo_track"), "p50_us"), "<=", 15.0, "µs"),
    Target("env_fine_4096", "the batched fine-plant env at N = 4096", "bench.json",
           ("env", FINE_4096, "steps_per_s"), ">=", 500000.0, "env-steps/s"),
    Target("loop_100hz_composed_over_bare_p50",
           "the composed loop's round trip over the bare ping-pong's at 100 Hz, p50",
           "loop_100hz.json",
           ("rates", pick(rate_hz=100.0), "product", "pid/timer/events+composed", "over_bare_p50"),
           "<=", 1.2, "x"),
    Target("loop_100hz_composed_over_bare_p99",
           "the composed loop's round trip over the bare ping-pong's at 100 Hz, p99",
           "loop_100hz.json",
           ("rates", pick(rate_hz=100.0), "product", "pid/timer/events+composed", "over_bare_p99"),
           "<=", 1.2, "x"),
    Target("loop_100hz_composed_p99", "the composed loop's round trip at 100 Hz, p99",
           "loop_100hz.json",
           ("rates", pick(rate_hz=100.0), "product", "pid/timer/events+composed", "p99_ms"),
           "<=", 1.5, "ms"),
    LOOP_1KHZ,
    Target("recorder_lossless_rate",
           "the highest flood rate the recorder takes beside the 1 kHz loop with nothing lost "
           "while the loop holds its rate target", "recorder.json", ("rates",), ">=",
           50000.0, "msg/s", reduce="max", then=("rate_hz",),
           where=((("lost",), "==", 0), (("loop", "achieved_rate_hz"), ">=", LOOP_1KHZ.bound))),
)}


def load(file: str, results: Path = RESULTS) -> Any:
    """results/<file>'s JSON."""
    return json.loads((results / file).read_text())
