"""RViz markers of the simulated robot: cables, end effector, cable exit points.

The geometry is :mod:`cdpr_ros.visualization.scene`'s (what the Foxglove scene draws too): a
box end effector as a CUBE with its orientation (a point one as a sphere), each cable from its
exit point to its attachment point in the world, coloured by its tension; a slack cable
(real tension below ``SLACK_TENSION``) dashed, thinner and white, in ns ``slack_cables``
(deleted while no cable is slack).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.plants import AnyPlant
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.visualization.scene import (
    EFFECTOR_COLOR,
    EXIT_COLOR,
    RGBA,
    Box,
    Lines,
    attachment_points_world,
    cable_lines,
    effector_shape,
)

CABLES_ID, EFFECTOR_ID, EXITS_ID, SLACK_ID = 0, 1, 2, 3


def markers(robot: RobotDescription, p: np.ndarray, frame_id: str, stamp: Any,
            orientation: np.ndarray | None = None, tensions: np.ndarray | None = None,
            real_tensions: np.ndarray | None = None) -> MarkerArray:
    """The markers for the end effector at ``p`` turned by ``orientation`` (w x y z; None:
    upright), its cables coloured by the applied ``tensions`` (None: grey) and drawn slack
    where ``real_tensions`` (None: unknown) are below the slack threshold."""
    k = len(robot.anchors)
    ends = attachment_points_world(p, orientation,
                                   robot.mechanics.end_effector.attachment_points(k))
    for values, what in ((tensions, "tensions"), (real_tensions, "real tensions")):
        if values is not None and np.size(values) != k:
            raise ValueError(f"{np.size(values)} cable {what} for a robot with {k} cables")
    taut, loose = cable_lines(robot.anchors, ends,
                              None if tensions is None else np.ravel(tensions),
                              None if real_tensions is None else np.ravel(real_tensions),
                              robot.tension_min, robot.tension_max)
    cables = _lines("cables", CABLES_ID, taut)
    slack = _lines("slack_cables", SLACK_ID, loose)
    if not loose.points.size:
        slack.action = Marker.DELETE
    shape = effector_shape(robot, p, orientation)
    effector = Marker(ns="end_effector", id=EFFECTOR_ID, action=Marker.ADD)
    effector.color = _color(EFFECTOR_COLOR)
    if isinstance(shape, Box):
        effector.type = Marker.CUBE
        w, x, y, z = (float(v) for v in shape.orientation)
        effector.pose.orientation.w, effector.pose.orientation.x = w, x
        effector.pose.orientation.y, effector.pose.orientation.z = y, z
        effector.scale.x, effector.scale.y, effector.scale.z = (float(v) for v in shape.size)
        effector.pose.position = _point(shape.centre)
    else:
        effector.type = Marker.SPHERE
        effector.pose.orientation.w = 1.0
        effector.scale.x = effector.scale.y = effector.scale.z = shape.diameter
        effector.pose.position = _point(shape.centres[0])
    exits = Marker(ns="exit_points", id=EXITS_ID, type=Marker.SPHERE_LIST, action=Marker.ADD)
    exits.scale.x = exits.scale.y = exits.scale.z = 0.04
    exits.color = _color(EXIT_COLOR)
    exits.points = [_point(a) for a in robot.anchors]
    exits.pose.orientation.w = 1.0
    out = [cables, effector, exits, slack]
    for m in out:
        m.header.stamp = stamp
        m.header.frame_id = frame_id
    return MarkerArray(markers=out)


def plant_markers(robot: RobotDescription, plant: AnyPlant, frame_id: str,
                  stamp: Any) -> MarkerArray:
    """:func:`markers` of robot 0 of ``plant``, coloured and judged slack by the tensions its
    state reports: MuJoCo's real tensions at the end effector (and its orientation); a
    point-mass plant's applied ones, which its rigid, massless transmission carries (no
    orientation)."""
    if isinstance(plant, MujocoPlant):
        real = plant.cable_tensions[0]
        return markers(robot, plant.position[0], frame_id, stamp, plant.orientation[0], real,
                       real)
    return markers(robot, plant.position[0], frame_id, stamp, None, plant.applied[0],
                   plant.applied[0])


def _lines(ns: str, marker_id: int, lines: Lines) -> Marker:
    marker = Marker(ns=ns, id=marker_id, type=Marker.LINE_LIST, action=Marker.ADD)
    marker.scale.x = lines.thickness
    marker.pose.orientation.w = 1.0
    marker.points = [_point(q) for q in lines.points]
    marker.colors = [_color(c) for c in lines.colors]
    marker.color = _color(lines.colors[0]) if lines.colors else ColorRGBA(a=1.0)
    return marker


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _color(c: RGBA) -> ColorRGBA:
    return ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3])
