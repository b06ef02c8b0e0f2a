"""Waypoint sequencing: the paper's protocol rule, in any unit of time.

Waypoint 0 is where the robot starts, so the first target is waypoint 1. The target moves on
to the next waypoint when the robot has arrived (within ``tolerance`` of it on every axis) or
once ``budget`` has passed since it became the target; the last waypoint is held. The offline
protocol (:func:`cdpr_ros.evaluation.protocols.run_waypoints`, time in control steps) and the
``trajectory_publisher`` node (time in nanoseconds) both run this one rule.
"""

from __future__ import annotations

import numpy as np

from cdpr_ros.reference.trajectories import (
    DEFAULT_CENTRE,
    PAPER_TRAJECTORIES,
    TimedTrajectory,
    waypoints,
)

SHAPES = PAPER_TRAJECTORIES  # the trajectories with a waypoint list of their own


def within_tolerance(position: np.ndarray, target: np.ndarray, tolerance: float) -> np.ndarray:
    """Arrived: ``|position - target| <= tolerance`` on every axis (last axis; batched)."""
    return np.all(np.abs(position - target) <= tolerance, axis=-1)


def waypoint_list(name: str, timed: TimedTrajectory, n: int | None = None,
                  centre: tuple[float, float, float] = DEFAULT_CENTRE,
                  radius: float | None = None) -> np.ndarray:
    """The waypoints of trajectory ``name``: the paper's list for a shape, else the start and
    the end of ``timed`` (point-to-point, hold)."""
    if name in SHAPES:
        return waypoints(name, n, centre, radius)
    return np.stack([timed.sample(0.0).position, timed.sample(timed.duration).position])


class WaypointSequencer:
    """Which waypoint is the target (:attr:`index`), advanced by :meth:`update`.

    Time is whatever the caller counts in (steps, nanoseconds); ``budget`` is in the same unit.
    ``tolerance`` (m) and ``budget`` may be changed between updates.
    """

    def __init__(self, points: np.ndarray, tolerance: float, budget: float) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3 or len(self.points) == 0:
            raise ValueError(f"waypoints must be a non-empty (K, 3) array, got shape "
                             f"{self.points.shape}")
        self.tolerance = tolerance
        self.budget = budget
        self.restart()

    def restart(self, now: float | None = None) -> None:
        """From the first target again; its budget runs from ``now`` (None: the next update)."""
        self.index = 1 if len(self.points) > 1 else 0
        self.since = now
        self.finished = len(self.points) == 1

    @property
    def target(self) -> np.ndarray:
        return self.points[self.index]

    @property
    def final(self) -> bool:
        """The target is the last waypoint."""
        return self.index == len(self.points) - 1

    def reached(self, position: np.ndarray) -> bool:
        return bool(within_tolerance(np.asarray(position, dtype=np.float64), self.target,
                                     self.tolerance))

    def update(self, now: float, position: np.ndarray | None = None,
               arrived: bool | None = None) -> bool:
        """Advance if the target is reached (``arrived``, or judged from ``position``) or its
        budget is spent; True when the target was done with (moved on, or the last one
        finished). The first update after :meth:`restart` without ``now`` only starts the
        budget's clock."""
        if self.since is None:
            self.since = now
            return False
        if self.finished:
            return False
        if arrived is None:
            if position is None:
                raise ValueError("update needs a position or arrived")
            arrived = self.reached(position)
        if not (arrived or now - self.since >= self.budget):
            return False
        self.since = now
        if self.final:
            self.finished = True
        else:
            self.index += 1
        return True
