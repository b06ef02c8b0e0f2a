"""Reference trajectories: the paper's waypoint lists and time-parameterized versions.

Waypoint lists follow REFERENCE.md exactly (circle n = 20; spirals of three n-point segments,
every third point kept). A :class:`TimedTrajectory` gives position, velocity and acceleration
at time ``t`` for the same shapes, traversed in ``period`` seconds of path time with a smooth
start and stop (the speed of the path parameter ramps with a smoothstep over ``ramp`` s at each
end, so the reference starts and ends at rest with continuous velocity and acceleration).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# The paper's three evaluation trajectories, in its order (tables, metrics, CLI defaults).
PAPER_TRAJECTORIES: tuple[str, ...] = ("circle", "spiral1", "spiral2")
TRAJECTORIES: tuple[str, ...] = (*PAPER_TRAJECTORIES, "point", "hold")
DEFAULT_CENTRE = (0.0, 0.0, 1.0)
TWO_PI = 2.0 * np.pi


# ----------------------------------------------------------------------------- planar shapes
# Each shape maps a path parameter u in [0, segments] to planar (x, y) offsets from the centre.
# Segment k covers u in [k, k + 1] with phi = 2 pi (u - k), as in the paper's formulas.

def _circle_xy(seg: np.ndarray, phi: np.ndarray, radius: float) -> np.ndarray:
    return np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=-1)


def _spiral1_xy(seg: np.ndarray, phi: np.ndarray, radius: float) -> np.ndarray:
    r = np.where(seg == 0, radius * phi, np.where(seg == 1, radius * TWO_PI,
                                                    radius * (TWO_PI - phi)))
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def _spiral2_xy(seg: np.ndarray, phi: np.ndarray, radius: float, offset: float) -> np.ndarray:
    rho = np.where(seg == 0, offset + radius * np.cos(phi),
                   np.where(seg == 1, offset + radius, offset + radius * np.cos(TWO_PI - phi)))
    return np.stack([rho * np.sin(phi), rho * np.cos(phi)], axis=-1)


@dataclass(frozen=True)
class Shape:
    """A planar closed path at height ``centre[2]``, in ``segments`` segments."""

    name: str
    segments: int
    xy: Callable[[np.ndarray, np.ndarray], np.ndarray]
    centre: tuple[float, float, float] = DEFAULT_CENTRE

    def position(self, u: ArrayLike) -> np.ndarray:
        """Points at path parameters ``u`` in [0, segments]: (...,) -> (..., 3)."""
        u = np.clip(np.asarray(u, dtype=np.float64), 0.0, self.segments)
        seg = np.minimum(np.floor(u), self.segments - 1)
        return self._at(seg, TWO_PI * (u - seg))

    def _at(self, seg: np.ndarray, phi: np.ndarray) -> np.ndarray:
        xy = self.xy(seg, phi)
        z = np.full(xy.shape[:-1] + (1,), self.centre[2])
        return np.concatenate([xy + np.asarray(self.centre[:2]), z], axis=-1)

    def derivatives(self, u: ArrayLike, h: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """dP/du and d2P/du2 by central differences inside the segment of ``u``."""
        u = np.clip(np.asarray(u, dtype=np.float64), 0.0, self.segments)
        seg = np.minimum(np.floor(u), self.segments - 1)
        phi = TWO_PI * (u - seg)
        dphi = TWO_PI * h
        p0, pp, pm = self._at(seg, phi), self._at(seg, phi + dphi), self._at(seg, phi - dphi)
        return (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / h**2


def make_shape(name: str, centre: tuple[float, float, float] = DEFAULT_CENTRE,
               radius: float | None = None) -> Shape:
    if name == "circle":
        r = 0.5 if radius is None else radius
        return Shape("circle", 1, lambda s, p: _circle_xy(s, p, r), centre)
    if name == "spiral1":
        r = 0.15 if radius is None else radius
        return Shape("spiral1", 3, lambda s, p: _spiral1_xy(s, p, r), centre)
    if name == "spiral2":
        r = 0.45 if radius is None else radius
        return Shape("spiral2", 3, lambda s, p: _spiral2_xy(s, p, r, 0.35), centre)
    raise ValueError(f"unknown shape {name!r}; expected circle, spiral1 or spiral2")


# ------------------------------------------------------------------------------- waypoints
def waypoints(name: str, n: int | None = None, centre: tuple[float, float, float] = DEFAULT_CENTRE,
              radius: float | None = None) -> np.ndarray:
    """The paper's waypoint list for ``circle`` (n = 20), ``spiral1`` or ``spiral2`` (n = 60).

    A circle has ``n`` points at ``phi = linspace(0, 2 pi, n)``; a spiral has three segments of
    ``n`` points each, of which every third is kept.
    """
    if name == "circle":
        n = 20 if n is None else n
        phi = np.linspace(0.0, TWO_PI, n)
        return make_shape("circle", centre, radius)._at(np.zeros(n), phi)
    if name in ("spiral1", "spiral2"):
        n = 60 if n is None else n
        shape = make_shape(name, centre, radius)
        phi = np.linspace(0.0, TWO_PI, n)
        pts = np.concatenate([shape._at(np.full(n, k), phi) for k in range(3)])
        return pts[::3]
    raise ValueError(f"no waypoint list for {name!r}; expected circle, spiral1 or spiral2")


# ----------------------------------------------------------------------------- timed refs
@dataclass(frozen=True)
class Sample:
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    final: bool


class TimedTrajectory:
    """A reference moving in time: ``sample(t)`` gives position, velocity, acceleration."""

    duration: float
    name: str

    def sample(self, t: float) -> Sample:
        raise NotImplementedError

    @property
    def start(self) -> np.ndarray:
        return self.sample(0.0).position


def _smooth_progress(t: float, ramp: float, total: float) -> tuple[float, float, float]:
    """Path time tau(t) on [0, total] and its derivatives: tau' ramps 0 -> 1 over the first
    ``ramp`` seconds by a smoothstep, stays 1, and ramps back to 0 over the last ``ramp``
    seconds, so the reference starts and stops at rest with continuous acceleration."""
    if ramp <= 0:
        t = min(max(t, 0.0), total)
        return t, (1.0 if 0 < t < total else 0.0), 0.0
    if t <= 0:
        return 0.0, 0.0, 0.0
    if t >= total:
        return total - ramp, 0.0, 0.0
    if t > total - ramp:  # mirror of the start
        tau, dtau, ddtau = _smooth_progress(total - t, ramp, total)
        return (total - ramp) - tau, dtau, -ddtau
    if t >= ramp:
        return t - ramp / 2.0, 1.0, 0.0
    x = t / ramp
    return ramp * (x**3 - x**4 / 2.0), 3 * x**2 - 2 * x**3, (6 * x - 6 * x**2) / ramp


class ShapeTrajectory(TimedTrajectory):
    """A shape traversed once: ``period`` seconds of path time, with a smooth start and stop
    of ``ramp`` seconds each (``duration = period + ramp``)."""

    def __init__(self, shape: Shape, period: float, ramp: float = 2.0) -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        if ramp < 0:
            raise ValueError(f"ramp must be >= 0, got {ramp}")
        self.shape = shape
        self.name = shape.name
        self.period = period
        self.ramp = ramp
        if 2 * ramp > period + ramp:
            raise ValueError(f"ramp {ramp} s is too long for a period of {period} s")
        self.duration = period + ramp

    def sample(self, t: float) -> Sample:
        tau, dtau, ddtau = _smooth_progress(t, self.ramp, self.duration)
        rate = self.shape.segments / self.period  # du / dtau
        u = min(tau * rate, float(self.shape.segments))
        moving = t < self.duration
        p = self.shape.position(u)
        if not moving:
            return Sample(p, np.zeros(3), np.zeros(3), True)
        d1, d2 = self.shape.derivatives(u)
        du, ddu = rate * dtau, rate * ddtau
        return Sample(p, d1 * du, d2 * du**2 + d1 * ddu, False)


class PointToPoint(TimedTrajectory):
    """Minimum-jerk motion from ``start`` to ``goal`` in ``duration`` seconds, then hold."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, duration: float) -> None:
        if not duration > 0:
            raise ValueError(f"duration must be positive, got {duration}")
        self.p0 = np.asarray(start, dtype=np.float64).reshape(3)
        self.p1 = np.asarray(goal, dtype=np.float64).reshape(3)
        self.duration = duration
        self.name = "point"

    def sample(self, t: float) -> Sample:
        T = self.duration
        x = min(max(t / T, 0.0), 1.0)
        s = 10 * x**3 - 15 * x**4 + 6 * x**5
        ds = (30 * x**2 - 60 * x**3 + 30 * x**4) / T
        dds = (60 * x - 180 * x**2 + 120 * x**3) / T**2
        d = self.p1 - self.p0
        if t >= T:
            return Sample(self.p1.copy(), np.zeros(3), np.zeros(3), True)
        return Sample(self.p0 + s * d, ds * d, dds * d, False)


class Hold(TimedTrajectory):
    """Stay at ``point`` for ``duration`` seconds."""

    def __init__(self, point: np.ndarray, duration: float) -> None:
        self.point = np.asarray(point, dtype=np.float64).reshape(3)
        self.duration = duration
        self.name = "hold"

    def sample(self, t: float) -> Sample:
        return Sample(self.point.copy(), np.zeros(3), np.zeros(3), t >= self.duration)


DEFAULT_PERIODS = {"circle": 10.0, "spiral1": 30.0, "spiral2": 30.0}


def make_timed(name: str, period: float | None = None, ramp: float = 2.0,
               centre: tuple[float, float, float] = DEFAULT_CENTRE, radius: float | None = None,
               start: np.ndarray | None = None, goal: np.ndarray | None = None) -> TimedTrajectory:
    """A timed trajectory by name: circle (10 s), spiral1 / spiral2 (30 s), point, hold."""
    if name in DEFAULT_PERIODS:
        return ShapeTrajectory(make_shape(name, centre, radius),
                               DEFAULT_PERIODS[name] if period is None else period, ramp)
    if name == "point":
        if start is None or goal is None:
            raise ValueError("point-to-point needs start and goal")
        return PointToPoint(start, goal, 5.0 if period is None else period)
    if name == "hold":
        return Hold(np.asarray(centre) if goal is None else goal, 5.0 if period is None else period)
    raise ValueError(f"unknown trajectory {name!r}; expected one of {TRAJECTORIES}")
