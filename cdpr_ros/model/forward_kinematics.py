"""Forward kinematics: the end-effector position from m >= 3 measured cable lengths.

The position ``c`` minimises ``sum_i (|c - a_i| - l_i)^2`` over the three coordinates, by
Gauss-Newton with a Levenberg-Marquardt fallback: each iteration solves the 3 x 3 normal
equations ``(J^T J + lambda diag(J^T J)) dc = -J^T r`` with ``J`` the cable unit vectors (the
rows of :func:`cdpr_ros.model.kinematics.jacobian`) and ``r`` the length residuals.
``lambda`` stays 0 (pure Gauss-Newton, quadratic convergence) while the cost falls and grows
only when a step would raise it. Warm-started from the previous estimate, a sample of a robot
moving at 1 m/s read at 100 Hz starts 1 cm from the answer and converges in at most 5
iterations (the last only finds the step below the tolerance).

Why not ``scipy.optimize.least_squares`` (the benchmark's baseline): it is
general (trust region, scaling, bounds, argument checks) and costs about 1.2 ms of CPU a call
here, 15 to 25 times this solver's 50 to 75 us warm for the same answer to 1e-9 m
(``python -m bench.fk_accuracy`` measures both: ``results/forward_kinematics.json``); at a
500 Hz encoder rate that is 60 % of a core. For 3 unknowns and a handful of cables numpy's
per-call overhead dominates too (``np.linalg.solve`` of a 3 x 3 alone costs ~12 us), so the
iteration runs on Python floats, the normal equations solved by their adjugate.

Cold start (no previous estimate): closed-form trilateration. Subtracting the mean of the
sphere equations ``|c|^2 - 2 a_i.c + |a_i|^2 = l_i^2`` leaves the linear system
``(a_i - mean a).c = ((|a_i|^2 - mean |a|^2) - (l_i^2 - mean l^2)) / 2``. With the exit points
spread in 3-D it fixes ``c``; with them in one plane (cdpr4: all at the top of the frame) it
fixes ``c`` up to a line normal to that plane, and the mean sphere equation gives two mirror
points on it: the one below the exit points is taken (a suspended robot hangs under them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

DOWN = np.array([0.0, 0.0, -1.0])
"""Where a suspended robot hangs from its exit points (world frame, z up)."""


@dataclass(frozen=True)
class FKSolution:
    """One forward-kinematics solve.

    ``position`` (m, world frame); ``residual_rms`` (m): RMS of measured minus model cable
    lengths at ``position`` (a few encoder quanta when the calibration is consistent);
    ``iterations``: Gauss-Newton / LM iterations taken; ``converged``: the last step was below
    the tolerance within the iteration limit; ``jacobian`` (m, 3): the cable unit vectors at
    ``position`` (length rates = ``jacobian @ velocity``); ``dilution`` (3,): the square roots
    of diag((J^T J)^-1), each axis's position error std per metre of independent length noise.
    """

    position: np.ndarray
    residual_rms: float
    iterations: int
    converged: bool
    jacobian: np.ndarray
    dilution: np.ndarray


class ForwardKinematics:
    """Least-squares forward kinematics of one robot, warm-started from its last estimate.

    ``anchors`` (m, 3): the cable exit points, m >= 3 and not all on one line. ``tolerance``
    (m): converged when a step is shorter than this. ``max_iterations``: the limit per solve.
    """

    def __init__(self, anchors: np.ndarray, *, tolerance: float = 1e-10,
                 max_iterations: int = 30) -> None:
        anchors = np.array(anchors, dtype=np.float64)
        if anchors.ndim != 2 or anchors.shape[1] != 3:
            raise ValueError(f"anchors must be (m, 3) exit points, got shape {anchors.shape}")
        if anchors.shape[0] < 3:
            raise ValueError(f"forward kinematics needs at least 3 cables, got {anchors.shape[0]}")
        if not np.all(np.isfinite(anchors)):
            raise ValueError("anchors must be finite")
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0 m, got {tolerance}")
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        self.anchors = anchors
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        centre = anchors.mean(axis=0)
        spread = anchors - centre
        _, sv, vt = np.linalg.svd(spread)
        rank = int(np.sum(sv > 1e-9 * max(sv[0], 1e-300)))
        if rank < 2:
            raise ValueError("anchors lie on one line: the position about it is undetermined")
        self._anchor_list = [tuple(a) for a in anchors.tolist()]
        self._centre = centre
        self._sq = np.einsum("ij,ij->i", anchors, anchors)
        self._spread_pinv = np.linalg.pinv(spread, rcond=1e-9)
        self._normal = vt[2] if rank == 2 else None
        self.last: np.ndarray | None = None

    @property
    def n_cables(self) -> int:
        return int(self.anchors.shape[0])

    def reset(self) -> None:
        """Forget the previous estimate: the next solve starts cold."""
        self.last = None

    def check_lengths(self, lengths: ArrayLike) -> list[float]:
        """``lengths`` as floats, one per cable, finite and >= 0 (else ValueError naming them)."""
        arr = np.asarray(lengths, dtype=np.float64)
        if arr.shape != (self.n_cables,):
            raise ValueError(f"expected {self.n_cables} cable lengths, got shape {arr.shape}")
        values: list[float] = arr.tolist()
        if all(math.isfinite(v) and v >= 0.0 for v in values):
            return values
        bad = [i for i, v in enumerate(values) if not math.isfinite(v)]
        if bad:
            raise ValueError(f"cable lengths must be finite: cable(s) {bad} are "
                             f"{[values[i] for i in bad]}")
        bad = [i for i, v in enumerate(values) if v < 0.0]
        raise ValueError(f"cable lengths must be >= 0 m: cable(s) {bad} are "
                         f"{[values[i] for i in bad]}")

    def cold_start(self, lengths: ArrayLike) -> np.ndarray:
        """Closed-form trilateration from the differences of squared lengths (see module)."""
        sq_len = np.square(self.check_lengths(lengths))
        rhs = 0.5 * ((self._sq - self._sq.mean()) - (sq_len - sq_len.mean()))
        c0 = self._spread_pinv @ rhs
        if self._normal is None:
            return c0
        # c = c0 + s n on the mean sphere: s^2 + 2 beta s + gamma = 0.
        n = self._normal
        beta = float(n @ (c0 - self._centre))
        gamma = float(c0 @ c0 - 2.0 * self._centre @ c0 + self._sq.mean() - sq_len.mean())
        root = math.sqrt(max(beta * beta - gamma, 0.0))
        s = -beta + root if float(n @ DOWN) >= 0 else -beta - root
        return c0 + s * n

    def _linearise(self, x: list[float], lengths: list[float]) -> _Linearisation:
        """Cost, normal matrix (upper triangle) and gradient of the length residuals at ``x``."""
        px, py, pz = x
        h11 = h12 = h13 = h22 = h23 = h33 = g1 = g2 = g3 = cost = 0.0
        units = []
        for (ax, ay, az), length in zip(self._anchor_list, lengths, strict=True):
            dx, dy, dz = px - ax, py - ay, pz - az
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            res = dist - length
            inv = 1.0 / max(dist, 1e-12)
            ux, uy, uz = dx * inv, dy * inv, dz * inv
            units.append((ux, uy, uz))
            h11 += ux * ux
            h12 += ux * uy
            h13 += ux * uz
            h22 += uy * uy
            h23 += uy * uz
            h33 += uz * uz
            g1 += ux * res
            g2 += uy * res
            g3 += uz * res
            cost += res * res
        return _Linearisation(cost, (h11, h12, h13, h22, h23, h33), (g1, g2, g3), units)

    def solve(self, lengths: ArrayLike, guess: ArrayLike | None = None) -> FKSolution:
        """The position whose cable lengths best match ``lengths`` (m), from ``guess``, else the
        previous converged estimate, else :meth:`cold_start`. Raises ValueError for a wrong
        count or non-finite / negative lengths (naming the cables)."""
        values = self.check_lengths(lengths)
        if guess is not None:
            start = np.array(guess, dtype=np.float64)
            if start.shape != (3,) or not np.all(np.isfinite(start)):
                raise ValueError(f"guess must be a finite 3-D point, got {guess!r}")
        elif self.last is not None:
            start = self.last
        else:
            start = self.cold_start(values)
        x: list[float] = start.tolist()
        lin = self._linearise(x, values)
        tol2 = self.tolerance * self.tolerance
        lam = 0.0
        converged = False
        iterations = 0
        while iterations < self.max_iterations:
            iterations += 1
            gn = _solve_sym3(lin.normal, lin.grad, 0.0)
            if gn is not None and _norm2(gn) <= tol2:
                # Below the tolerance: take it (the residuals and units of ``lin`` are then
                # those of a point within the tolerance) and stop.
                x = [x[0] + gn[0], x[1] + gn[1], x[2] + gn[2]]
                converged = True
                break
            if gn is None:
                lam = max(lam, 1e-3)
            step = gn if lam == 0.0 else _solve_sym3(lin.normal, lin.grad, lam)
            if step is None:  # singular even damped: a point where no cable has a direction
                break
            x_new = [x[0] + step[0], x[1] + step[1], x[2] + step[2]]
            lin_new = self._linearise(x_new, values)
            # A Gauss-Newton step of under 1000 tolerances that "raises" the cost is rounding
            # (the cost of ~2 m lengths is only good to ~1e-16 m times the residual): take it.
            if lin_new.cost <= lin.cost or (lam == 0.0 and _norm2(step) <= 1e6 * tol2):
                x, lin = x_new, lin_new
                lam = 0.0 if lam < 1e-6 else 0.1 * lam  # back towards Gauss-Newton
            else:
                lam = max(10.0 * lam, 1e-3)
        position = np.array(x)
        self.last = position.copy() if converged else None
        return FKSolution(position, math.sqrt(lin.cost / self.n_cables), iterations, converged,
                          np.array(lin.units), _dilution(lin.normal))


@dataclass(frozen=True)
class _Linearisation:
    cost: float
    normal: tuple[float, float, float, float, float, float]  # h11 h12 h13 h22 h23 h33
    grad: tuple[float, float, float]
    units: list[tuple[float, float, float]]


def velocity_from_rates(jacobian: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """The velocity (m/s) whose length rates ``jacobian @ v`` best match ``rates`` (m/s), in
    the least-squares sense (the pseudo-inverse of ``jacobian``, by the 3 x 3 normal equations).
    """
    normal = jacobian.T @ jacobian
    grad = -(jacobian.T @ rates)
    h = (normal[0, 0], normal[0, 1], normal[0, 2], normal[1, 1], normal[1, 2], normal[2, 2])
    out = _solve_sym3(h, (grad[0], grad[1], grad[2]), 0.0)
    if out is None:
        raise ValueError("the cable directions do not span 3-D: velocity undetermined")
    return np.array(out)


def _dilution(h: tuple[float, float, float, float, float, float]) -> np.ndarray:
    """sqrt(diag(H^-1)) of the symmetric 3 x 3 ``H`` (inf where it is singular)."""
    h11, h12, h13, h22, h23, h33 = h
    c11 = h22 * h33 - h23 * h23
    c22 = h11 * h33 - h13 * h13
    c33 = h11 * h22 - h12 * h12
    det = h11 * c11 + h12 * (h13 * h23 - h12 * h33) + h13 * (h12 * h23 - h13 * h22)
    if not det > 0:
        return np.full(3, np.inf)
    return np.sqrt(np.array([c11, c22, c33]) / det)


def _norm2(v: tuple[float, float, float]) -> float:
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _solve_sym3(h: tuple[float, float, float, float, float, float],
                g: tuple[float, float, float], lam: float) -> tuple[float, float, float] | None:
    """``-(H + lam D)^-1 g`` for the symmetric 3 x 3 ``H`` by its adjugate (None if singular);
    ``D`` is diag(H), floored at 1e-9 of the trace so a flat direction is damped too."""
    h11, h12, h13, h22, h23, h33 = h
    if lam:
        floor = 1e-9 * (h11 + h22 + h33)
        h11 += lam * max(h11, floor)
        h22 += lam * max(h22, floor)
        h33 += lam * max(h33, floor)
    c11 = h22 * h33 - h23 * h23
    c12 = h13 * h23 - h12 * h33
    c13 = h12 * h23 - h13 * h22
    det = h11 * c11 + h12 * c12 + h13 * c13
    scale = h11 + h22 + h33
    if not det > 1e-12 * scale * scale * scale:
        return None
    c22 = h11 * h33 - h13 * h13
    c23 = h12 * h13 - h11 * h23
    c33 = h11 * h22 - h12 * h12
    g1, g2, g3 = g
    return (-(c11 * g1 + c12 * g2 + c13 * g3) / det,
            -(c12 * g1 + c22 * g2 + c23 * g3) / det,
            -(c13 * g1 + c23 * g2 + c33 * g3) / det)
