"""What a 3-D view of the robot shows, as plain geometry: the frame, the cable exit points, the
cables coloured by tension (a slack one dashed, thin and white), the end effector (a box drawn
with its orientation, or a sphere for a point), the reference's recent path and the end
effector's recent trail. ROS-free and viewer-free (``foxglove_scene`` turns it into Foxglove's
SceneUpdate, ``sim_node.markers`` the cables and end effector into RViz markers);
:class:`SceneState` keeps what arrives and :meth:`SceneState.entities` draws it.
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
SLACK_COLOR: RGBA = (1.0, 1.0, 1.0, 1.0)  # white: no colour of the tension scale
SLACK_TENSION = 1e-3  # N: a cable whose real tension is below this is slack (carries nothing)
CABLE_THICKNESS = 0.006  # m
SLACK_THICKNESS = 0.003  # m: a slack cable is drawn thin and dashed
SLACK_DASH = 0.03  # m, about: the length of a slack cable's dashes (and of the gaps)
POINT_DIAMETER = 0.05  # m: the sphere drawn for a point end effector
IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])  # w x y z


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
class Box:
    centre: np.ndarray  # (3,), m
    orientation: np.ndarray  # (4,) unit quaternion w x y z, body to world
    size: np.ndarray  # (3,) edges along the body axes, m
    color: RGBA


@dataclass(frozen=True)
class Entity:
    """One named thing in the scene (replaced as a whole on every update)."""

    id: str
    lines: tuple[Lines, ...] = ()
    spheres: tuple[Spheres, ...] = ()
    boxes: tuple[Box, ...] = ()


def unit_quaternion(orientation: np.ndarray | None) -> np.ndarray:
    """``orientation`` (w x y z; None: upright) normalised; an error unless 4 finite numbers
    of non-zero norm."""
    if orientation is None:
        return IDENTITY_QUATERNION.copy()
    q = np.asarray(orientation, dtype=np.float64).ravel()
    norm = float(np.linalg.norm(q)) if q.shape == (4,) and np.all(np.isfinite(q)) else 0.0
    if norm < 1e-9:
        raise ValueError(f"orientation must be 4 finite numbers (w, x, y, z) of non-zero norm, "
                         f"got {np.asarray(orientation).tolist()}")
    return q / norm


def rotation_matrix(orientation: np.ndarray | None) -> np.ndarray:
    """The (3, 3) rotation, body to world, of the quaternion ``orientation`` (w x y z)."""
    w, x, y, z = unit_quaternion(orientation)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def attachment_points_world(position: np.ndarray, orientation: np.ndarray | None,
                            attachments: np.ndarray) -> np.ndarray:
    """(k, 3) world points of the body-frame ``attachments`` (k, 3) of an end effector at
    ``position`` turned by ``orientation``: ``position + R @ a``."""
    p = np.asarray(position, dtype=np.float64).reshape(3)
    return p + np.asarray(attachments, dtype=np.float64) @ rotation_matrix(orientation).T


def slack(tensions: np.ndarray) -> np.ndarray:
    """Which cables are slack: real tension below :data:`SLACK_TENSION` (NaN is not slack)."""
    return np.asarray(tensions, dtype=np.float64) < SLACK_TENSION


def dashes(start: np.ndarray, end: np.ndarray, dash: float = SLACK_DASH) -> np.ndarray:
    """(2m, 3) segment end points of a dashed line from ``start`` to ``end``: m dashes of
    about ``dash`` and m - 1 equal gaps, the first dash at ``start``, the last at ``end``."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    m = max(1, int(np.ceil((float(np.linalg.norm(end - start)) / dash + 1) / 2)))
    # 2m - 1 equal pieces; dash i is piece 2i, so the points pair up as (0, 1), (2, 3) ...
    return start + (np.arange(2 * m) / (2 * m - 1))[:, None] * (end - start)


def cable_lines(exits: np.ndarray, ends: np.ndarray, tensions: np.ndarray | None,
                real_tensions: np.ndarray | None, low: float, high: float
                ) -> tuple[Lines, Lines]:
    """The cables from ``exits`` to ``ends`` (k, 3): the taut ones as segments coloured by
    ``tensions`` (:func:`tension_color`; None: grey), the slack ones (by ``real_tensions``;
    None: none slack) dashed in :data:`SLACK_COLOR`, thinner. Either may hold no points."""
    k = len(exits)
    loose = np.zeros(k, dtype=bool) if real_tensions is None else slack(real_tensions)
    taut = [i for i in range(k) if not loose[i]]
    points = np.stack([exits[taut], ends[taut]], axis=1).reshape(-1, 3)
    colors = [UNKNOWN_TENSION if tensions is None else
              tension_color(float(tensions[i]), low, high) for i in taut]
    dashed = [dashes(exits[i], ends[i]) for i in range(k) if loose[i]]
    slack_points = np.concatenate(dashed) if dashed else np.zeros((0, 3))
    return (Lines(points, tuple(c for c in colors for _ in range(2)), CABLE_THICKNESS),
            Lines(slack_points, (SLACK_COLOR,) * len(slack_points), SLACK_THICKNESS))


def effector_shape(robot: RobotDescription, position: np.ndarray,
                   orientation: np.ndarray | None = None) -> Box | Spheres:
    """The end effector: a box of the robot's ``end_effector.size`` turned by ``orientation``,
    else a sphere of :data:`POINT_DIAMETER` (a point has no orientation to show)."""
    p = np.asarray(position, dtype=np.float64).reshape(3)
    size = robot.mechanics.end_effector.size
    if size is None:
        return Spheres(p[None, :], POINT_DIAMETER, EFFECTOR_COLOR)
    return Box(p, unit_quaternion(orientation), np.array(size), EFFECTOR_COLOR)


def effector_entities(robot: RobotDescription, position: np.ndarray,
                      orientation: np.ndarray | None = None,
                      tensions: np.ndarray | None = None,
                      real_tensions: np.ndarray | None = None) -> list[Entity]:
    """The cables, from each exit point to its attachment point in the world, and the end
    effector, at ``position`` turned by ``orientation`` (w x y z; None: upright). A cable is
    coloured by its ``tensions`` (N, cable order, the applied ones; None: grey) and drawn
    slack where its ``real_tensions`` (at the end effector; None: unknown) are below
    :data:`SLACK_TENSION`."""
    k = len(robot.anchors)
    tensions, real_tensions = (None if x is None else _per_cable(x, k, what)
                               for x, what in ((tensions, "tensions"),
                                               (real_tensions, "real tensions")))
    ends = attachment_points_world(
        position, orientation, robot.mechanics.end_effector.attachment_points(k))
    lines = tuple(x for x in cable_lines(robot.anchors, ends, tensions, real_tensions,
                                         robot.tension_min, robot.tension_max)
                  if len(x.points))
    shape = effector_shape(robot, position, orientation)
    return [Entity("cables", lines=lines),
            Entity("end_effector", spheres=(shape,) if isinstance(shape, Spheres) else (),
                   boxes=(shape,) if isinstance(shape, Box) else ())]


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
    orientation: np.ndarray | None = None  # w x y z; None: upright (nothing reported it)
    tensions: np.ndarray | None = None
    real_tensions: np.ndarray | None = None
    trail: deque[tuple[float, np.ndarray]] = field(default_factory=deque)
    reference: deque[tuple[float, np.ndarray]] = field(default_factory=deque)

    def on_state(self, t: float, position: np.ndarray) -> None:
        self.position = np.asarray(position, dtype=np.float64).reshape(3)
        _append(self.trail, t, self.position, self.trail_duration)

    def on_tensions(self, tensions: np.ndarray, real_tensions: np.ndarray | None = None
                    ) -> None:
        """The applied ``tensions`` (the cables' colours) and, where known, the
        ``real_tensions`` at the end effector (which cables are slack)."""
        k = len(self.robot.anchors)
        self.tensions = _per_cable(tensions, k, "cable forces")
        self.real_tensions = None if real_tensions is None else _per_cable(
            real_tensions, k, "real tensions")

    def on_orientation(self, orientation: np.ndarray) -> None:
        self.orientation = unit_quaternion(orientation)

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
        out += effector_entities(robot, self.position, self.orientation, self.tensions,
                                 self.real_tensions)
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


def _per_cable(values: np.ndarray, k: int, what: str) -> np.ndarray:
    out = np.asarray(values, dtype=np.float64).ravel()
    if out.shape != (k,):
        raise ValueError(f"{out.size} {what} for a robot with {k} cables")
    return out
