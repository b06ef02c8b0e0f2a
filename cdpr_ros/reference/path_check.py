"""Does a reference stay inside the workspace? Every point of its path, not only the centre.

A timed shape is checked along its whole path parameter (``PER_SEGMENT`` points per segment,
spacing a few mm on the paper's shapes), a point-to-point along its straight line from where it
starts (at its goal only when it starts outside: the way back in), a hold at its point, and a
waypoint list at every waypoint (the box is convex, so the straight moves between waypoints
stay inside when the waypoints do). The reason names the parameters that shape the path and
gives the workspace bounds.
"""

from __future__ import annotations

import numpy as np

from cdpr_ros.model.robot import Box
from cdpr_ros.reference.trajectories import (
    Hold,
    PointToPoint,
    ShapeTrajectory,
    TimedTrajectory,
)

PER_SEGMENT = 2000  # path samples per shape segment (0.5 m circle: 1.6 mm apart)
GENERIC_SAMPLES = 2000  # samples in time of any other TimedTrajectory


def path_points(timed: TimedTrajectory) -> np.ndarray:
    """Points along the whole path of ``timed`` (K, 3)."""
    if isinstance(timed, ShapeTrajectory):
        segments = timed.shape.segments
        return timed.shape.position(np.linspace(0.0, segments, PER_SEGMENT * segments + 1))
    if isinstance(timed, PointToPoint):
        s = np.linspace(0.0, 1.0, GENERIC_SAMPLES)[:, None]
        return timed.p0 + s * (timed.p1 - timed.p0)
    if isinstance(timed, Hold):
        return timed.point[None, :]
    times = np.linspace(0.0, timed.duration, GENERIC_SAMPLES)
    return np.stack([timed.sample(float(t)).position for t in times])


def describe_box(box: Box) -> str:
    """``x [lo, hi], y [lo, hi], z [lo, hi] m``."""
    return ", ".join(f"{axis} [{lo:g}, {hi:g}]"
                     for axis, lo, hi in zip("xyz", box.low, box.high, strict=True)) + " m"


def _span(lo: np.ndarray, hi: np.ndarray) -> str:
    return ", ".join(f"{axis} [{a:.4g}, {b:.4g}]" for axis, a, b in zip("xyz", lo, hi,
                                                                         strict=True))


def outside_error(points: np.ndarray, box: Box, what: str) -> str | None:
    """Why ``points`` (K, 3) of ``what`` are not all inside ``box``, or None if they are."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = box.contains(points)
    if bool(np.all(inside)):
        return None
    out = points[~inside]
    excess = np.maximum(box.low - out, 0.0) + np.maximum(out - box.high, 0.0)
    worst = out[int(np.argmax(np.max(excess, axis=1)))]
    lo, hi = points.min(axis=0), points.max(axis=0)
    return (f"{what} leaves the workspace: {int(np.count_nonzero(~inside))} of {len(points)} "
            f"path points outside, e.g. {np.round(worst, 4).tolist()} (path spans "
            f"{_span(lo, hi)}); workspace {describe_box(box)}")


def reference_error(timed: TimedTrajectory, waypoints: np.ndarray | None, box: Box,
                    what: str) -> str | None:
    """Why the published path leaves ``box``: the waypoints if given, else the timed path.

    A point-to-point that starts outside (the robot is there) is checked at its goal only: the
    box is convex, so the straight way back in never leaves it again, and refusing it would
    strand the robot.
    """
    points = path_points(timed) if waypoints is None else np.asarray(waypoints)
    if isinstance(timed, PointToPoint) and not bool(box.contains(timed.p0)):
        points = points[-1:]
    return outside_error(points, box, what)
