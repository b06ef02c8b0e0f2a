"""What a 3-D view of the robot shows, as plain geometry: the frame, the cable exit points, the
cables coloured by tension, the end effector, the reference's recent path and the end
effector's recent trail. ROS-free and viewer-free (``foxglove_scene`` turns it into Foxglove's
SceneUpdate); :class:`SceneState` keeps what arrives and :meth:`SceneState.entities` draws it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from cdpr_ros.model.robot import RobotDescription

RGBA = tuple[float, float, float, float]
FRAME_COLOR: RGBA = (0.6, 0.6, 0.6, 1.0)
EXIT_COLOR: RGBA = (1.0, 0.3, 0.3, 1.0)
EFFECTOR_COLOR: RGBA = (0.2, 0.5, 1.0, 1.0)
REFERENCE_COLOR: RGBA = (0.1, 0.8, 0.1, 1.0)
TRAIL_COLOR: RGBA = (0.2, 0.5, 1.0, 0.6)
UNKNOWN_TENSION: RGBA = (0.8, 0.8, 0.8, 1.0)  # no command seen yet
OUT_OF_LIMITS: RGBA = (1.0, 0.0, 1.0, 1.0)  # below tension_min or above tension_max


def tension_color(tension: float, low: float, high: float) -> RGBA:
    """Blue at ``low`` through green to red at ``high``; magenta outside [low, high] (or NaN)."""
    if not (low <= tension <= high) or high <= low:
        return OUT_OF_LIMITS
    s = (tension - low) / (high - low)
    if s < 0.5:
        return (0.0, 2.0 * s, 1.0 - 2.0 * s, 1.0)
    return (2.0 * s - 1.0, 2.0 - 2.0 * s, 0.0, 1.0)


@dataclass(frozen=True)
class Lines:
    """Line segments (``strip`` False: points pair up) or a polyline (``strip`` True)."""

    points: np.ndarray  # (k, 3), m
    colors: tuple[RGBA, ...]  # one per point
    thickness: float  # m
    strip: bool = False


@dataclass(frozen=True)
class Spheres:
    centres: np.ndarray  # (k, 3), m
    diameter: float  # m
    color: RGBA


@dataclass(frozen=True)
class Entity:
    """One named thing in the scene (replaced as a whole on every update)."""

    id: str
    lines: tuple[Lines, ...] = ()
    spheres: tuple[Spheres, ...] = ()


def frame_edges(robot: RobotDescription) -> np.ndarray:
    """(2k, 3) segment end points of the frame: a post from each exit point to the floor and
    the top ring through the exit points in order."""
    anchors = robot.anchors
    floor = anchors.copy()
    floor[:, 2] = 0.0
    posts = np.stack([anchors, floor], axis=1).reshape(-1, 3)
    ring = np.stack([anchors, np.roll(anchors, -1, axis=0)], axis=1).reshape(-1, 3)
    return np.concatenate([posts, ring])


@dataclass
class SceneState:
    """The newest state, tensions and the recent reference and trail, by receive time (s)."""

    robot: RobotDescription
    trail_duration: float = 5.0  # s of end-effector positions drawn
    reference_duration: float = 60.0  # s of setpoints drawn (a whole spiral at its default)
    position: np.ndarray | None = None
    tensions: np.ndarray | None = None
    trail: deque[tuple[float, np.ndarray]] = field(default_factory=deque)
    reference: deque[tuple[float, np.ndarray]] = field(default_factory=deque)

    def on_state(self, t: float, position: np.ndarray) -> None:
        self.position = np.asarray(position, dtype=np.float64).reshape(3)
        _append(self.trail, t, self.position, self.trail_duration)

    def on_tensions(self, tensions: np.ndarray) -> None:
        tensions = np.asarray(tensions, dtype=np.float64).ravel()
        if tensions.shape != (len(self.robot.anchors),):
            raise ValueError(f"{tensions.size} cable forces for a robot with "
                             f"{len(self.robot.anchors)} cables")
        self.tensions = tensions

    def on_setpoint(self, t: float, position: np.ndarray) -> None:
        _append(self.reference, t, np.asarray(position, dtype=np.float64).reshape(3),
                self.reference_duration)

    def entities(self) -> list[Entity]:
        """Everything to draw now (the cables, effector and trail once a state has arrived)."""
        robot = self.robot
        edges = frame_edges(robot)
        out = [Entity("frame", lines=(Lines(edges, (FRAME_COLOR,) * len(edges), 0.01),)),
               Entity("exit_points", spheres=(Spheres(robot.anchors, 0.04, EXIT_COLOR),))]
        if len(self.reference) > 1:
            path = np.array([p for _, p in self.reference])
            out.append(Entity("reference", lines=(
                Lines(path, (REFERENCE_COLOR,) * len(path), 0.004, strip=True),)))
        if self.position is None:
            return out
        p = self.position
        cables = np.stack([robot.anchors, np.broadcast_to(p, robot.anchors.shape)],
                          axis=1).reshape(-1, 3)
        if self.tensions is None:
            colors = [UNKNOWN_TENSION] * len(robot.anchors)
        else:
            colors = [tension_color(float(t), robot.tension_min, robot.tension_max)
                      for t in self.tensions]
        out.append(Entity("cables", lines=(
            Lines(cables, tuple(c for c in colors for _ in range(2)), 0.006),)))
        out.append(Entity("end_effector", spheres=(Spheres(p[None, :], 0.05, EFFECTOR_COLOR),)))
        if len(self.trail) > 1:
            trail = np.array([q for _, q in self.trail])
            out.append(Entity("trail", lines=(
                Lines(trail, (TRAIL_COLOR,) * len(trail), 0.003, strip=True),)))
        return out


def _append(buffer: deque[tuple[float, np.ndarray]], t: float, p: np.ndarray,
            duration: float) -> None:
    """Append ``(t, p)`` and drop what is older than ``duration`` before ``t`` (O(1) each)."""
    buffer.append((t, p))
    while buffer and buffer[0][0] < t - duration:
        buffer.popleft()
