"""The scene of :mod:`cdpr_ros.visualization.scene` as Foxglove's ``foxglove.SceneUpdate``
(the foxglove-sdk's protobuf schema, drawn by the app's 3D panel)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from cdpr_ros.visualization.scene import RGBA, Box, Entity, Lines, Spheres

UPRIGHT = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
IDENTITY = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=UPRIGHT)


def scene_update(entities: Sequence[Entity], stamp_ns: int, frame_id: str) -> SceneUpdate:
    """One SceneUpdate that adds or replaces every entity, stamped ``stamp_ns`` in ``frame_id``."""
    stamp = Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
    return SceneUpdate(entities=[
        SceneEntity(timestamp=stamp, frame_id=frame_id, id=e.id,
                    lines=[_line(x) for x in e.lines],
                    spheres=[s for group in e.spheres for s in _spheres(group)],
                    cubes=[_cube(b) for b in e.boxes])
        for e in entities])


def _color(c: RGBA) -> Color:
    return Color(r=c[0], g=c[1], b=c[2], a=c[3])


def _point(p: np.ndarray) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _line(lines: Lines) -> LinePrimitive:
    kind = LinePrimitiveLineType.LineStrip if lines.strip else LinePrimitiveLineType.LineList
    return LinePrimitive(type=kind, pose=IDENTITY, thickness=lines.thickness,
                         points=[_point(p) for p in lines.points],
                         colors=[_color(c) for c in lines.colors])


def _spheres(group: Spheres) -> list[SpherePrimitive]:
    size = Vector3(x=group.diameter, y=group.diameter, z=group.diameter)
    return [SpherePrimitive(pose=Pose(position=Vector3(x=float(c[0]), y=float(c[1]),
                                                       z=float(c[2])),
                                      orientation=UPRIGHT),
                            size=size, color=_color(group.color))
            for c in group.centres]


def _cube(box: Box) -> CubePrimitive:
    w, x, y, z = (float(v) for v in box.orientation)
    return CubePrimitive(
        pose=Pose(position=Vector3(x=float(box.centre[0]), y=float(box.centre[1]),
                                   z=float(box.centre[2])),
                  orientation=Quaternion(x=x, y=y, z=z, w=w)),
        size=Vector3(x=float(box.size[0]), y=float(box.size[1]), z=float(box.size[2])),
        color=_color(box.color))
