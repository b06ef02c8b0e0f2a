"""RViz markers of the simulated robot: cables, end effector, cable exit points."""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from cdpr_ros.model.robot import RobotDescription


def markers(robot: RobotDescription, p: np.ndarray, frame_id: str, stamp: Any) -> MarkerArray:
    """The markers for the end effector at ``p``."""
    cables = Marker(ns="cables", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
    cables.scale.x = 0.005
    cables.color = ColorRGBA(r=0.9, g=0.9, b=0.2, a=1.0)
    end = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    for anchor in robot.anchors:
        cables.points += [Point(x=float(anchor[0]), y=float(anchor[1]),
                                z=float(anchor[2])), end]
    effector = Marker(ns="end_effector", id=1, type=Marker.SPHERE, action=Marker.ADD)
    effector.pose.position = end
    effector.pose.orientation.w = 1.0
    effector.scale.x = effector.scale.y = effector.scale.z = 0.05
    effector.color = ColorRGBA(r=0.2, g=0.5, b=1.0, a=1.0)
    exits = Marker(ns="exit_points", id=2, type=Marker.SPHERE_LIST, action=Marker.ADD)
    exits.scale.x = exits.scale.y = exits.scale.z = 0.04
    exits.color = ColorRGBA(r=1.0, g=0.3, b=0.3, a=1.0)
    exits.points = [Point(x=float(a[0]), y=float(a[1]), z=float(a[2]))
                    for a in robot.anchors]
    exits.pose.orientation.w = cables.pose.orientation.w = 1.0
    for m in (cables, effector, exits):
        m.header.stamp = stamp
        m.header.frame_id = frame_id
    return MarkerArray(markers=[cables, effector, exits])
