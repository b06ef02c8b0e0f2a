"""The box end effector in the 3-D views (#24): the box drawn turned by its orientation, each
cable from its exit point to its corner in the world, a slack cable dashed, thin and white, in
the pure scene (cdpr_ros.visualization.scene), Foxglove's SceneUpdate and the RViz markers
(sim_node.markers); the point end effector drawn as before."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from foxglove.messages import SceneUpdate
from test_foxglove_bridge import decode_protobuf
from visualization_msgs.msg import Marker

from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.plants import make_plant
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.visualization.foxglove_scene import scene_update
from cdpr_ros.visualization.scene import (
    CABLE_THICKNESS,
    EFFECTOR_COLOR,
    POINT_DIAMETER,
    SLACK_COLOR,
    SLACK_DASH,
    SLACK_TENSION,
    SLACK_THICKNESS,
    Box,
    SceneState,
    attachment_points_world,
    dashes,
    effector_entities,
    rotation_matrix,
    tension_color,
)
from sim_node.markers import markers, plant_markers

POINT = load_robot()
CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
BOX = RobotDescription.from_dict({**POINT.to_dict(), "end_effector": {
    "size": [0.1, 0.2, 0.3], "attachments": CORNERS}})
P = np.array([0.5, 0.1, 1.0])
# 90 degrees about z: body x -> world y, body y -> world -x
QZ90 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
# an arbitrary turn (not normalised: the functions normalise)
Q = np.array([0.9, 0.3, -0.2, 0.4])


def test_attachment_points_of_a_turned_box_in_the_world():
    ends = attachment_points_world(P, QZ90, np.array(CORNERS))
    np.testing.assert_allclose(ends - P, [[0.05, -0.05, 0.05], [0.05, 0.05, 0.05],
                                          [-0.05, 0.05, 0.05], [-0.05, -0.05, 0.05]],
                               atol=1e-15)
    np.testing.assert_allclose(attachment_points_world(P, None, np.array(CORNERS)),
                               P + np.array(CORNERS))
    # 180 degrees about x: (x, y, z) -> (x, -y, -z)
    np.testing.assert_allclose(attachment_points_world(np.zeros(3), [0, 1, 0, 0], CORNERS),
                               np.array(CORNERS) * [1, -1, -1], atol=1e-15)
    rot = rotation_matrix(Q)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_array_equal(rotation_matrix(2 * Q), rot)  # scale does not matter
    for bad in ([0, 0, 0, 0], [1, 0, 0], [np.nan, 0, 0, 1]):
        with pytest.raises(ValueError, match=r"orientation must be 4 finite numbers \(w, x, "):
            rotation_matrix(np.array(bad, dtype=float))


def test_attachment_points_are_where_mujoco_puts_the_corners():
    """An engine no one here wrote: the box's corner sites of the MuJoCo model."""
    plant = MujocoPlant(BOX)
    plant.reset(P[None], orientation=Q)
    sites = plant.data[0].site_xpos[plant.cable.attach_sites]
    np.testing.assert_allclose(
        attachment_points_world(plant.position[0], plant.orientation[0], np.array(CORNERS)),
        sites, atol=1e-12)


def test_box_is_drawn_turned_with_cables_to_its_corners():
    entities = {e.id: e for e in effector_entities(BOX, P, Q, [1.0, 5.0, 10.0, 15.0],
                                                    [1.0, 5.0, 10.0, 15.0])}
    (box,) = entities["end_effector"].boxes
    assert entities["end_effector"].spheres == ()
    np.testing.assert_array_equal(box.centre, P)
    np.testing.assert_allclose(box.orientation, Q / np.linalg.norm(Q))
    np.testing.assert_array_equal(box.size, [0.1, 0.2, 0.3])
    (cables,) = entities["cables"].lines  # none slack
    np.testing.assert_array_equal(cables.points[0::2], BOX.anchors)
    np.testing.assert_allclose(cables.points[1::2],
                               P + np.array(CORNERS) @ rotation_matrix(Q).T)
    assert cables.colors[0] == tension_color(1.0, BOX.tension_min, BOX.tension_max)
    assert cables.colors[7] == (1.0, 0.0, 0.0, 1.0)  # 15 N = tension_max: red


def test_a_slack_cable_is_dashed_thin_and_white():
    real = np.array([0.0, 5.0, 0.5 * SLACK_TENSION, 2 * SLACK_TENSION])
    applied = np.array([3.0, 5.0, 7.0, 9.0])
    entities = {e.id: e for e in effector_entities(BOX, P, Q, applied, real)}
    taut, loose = entities["cables"].lines
    ends = attachment_points_world(P, Q, np.array(CORNERS))
    # cables 1 and 3 taut, coloured by the applied tension
    np.testing.assert_array_equal(taut.points, [BOX.anchors[1], ends[1], BOX.anchors[3],
                                                ends[3]])
    assert taut.colors[0] == tension_color(5.0, BOX.tension_min, BOX.tension_max)
    assert taut.colors[2] == tension_color(9.0, BOX.tension_min, BOX.tension_max)
    assert taut.thickness == CABLE_THICKNESS and not taut.strip
    # cables 0 and 2: dashes from the exit point to the corner, white, thinner
    assert set(loose.colors) == {SLACK_COLOR} and loose.thickness == SLACK_THICKNESS
    assert SLACK_COLOR not in {tension_color(t, 0.0, 15.0) for t in np.linspace(0, 15, 301)}
    zero = dashes(BOX.anchors[0], ends[0])
    two = dashes(BOX.anchors[2], ends[2])
    np.testing.assert_array_equal(loose.points, np.concatenate([zero, two]))
    assert len(zero) > 20  # a metre or so of cable: many dashes
    np.testing.assert_array_equal(zero[0], BOX.anchors[0])
    np.testing.assert_allclose(zero[-1], ends[0], atol=1e-15)
    # nothing slack without real tensions (the applied ones colour only)
    (only,) = {e.id: e for e in effector_entities(BOX, P, Q, applied)}["cables"].lines
    assert len(only.points) == 8


def test_dashes_are_equal_and_as_long_as_their_gaps():
    start, end = np.zeros(3), np.array([0.0, 0.3, 0.4])  # 0.5 m
    d = dashes(start, end)
    pieces = np.linalg.norm(np.diff(d, axis=0), axis=1)  # dash, gap, dash, ... dash
    np.testing.assert_allclose(pieces, pieces[0])
    assert len(d) % 2 == 0 and 0.5 * SLACK_DASH < pieces[0] <= SLACK_DASH
    np.testing.assert_array_equal(dashes(start, np.array([0.0, 0.0, 1e-3])),
                                  [start, [0.0, 0.0, 1e-3]])  # shorter than a dash: one


def test_point_end_effector_is_drawn_as_before():
    entities = {e.id: e for e in effector_entities(POINT, P, QZ90, [1.0, 2.0, 3.0, 4.0])}
    (sphere,) = entities["end_effector"].spheres
    assert entities["end_effector"].boxes == ()
    np.testing.assert_array_equal(sphere.centres, P[None, :])
    assert (sphere.diameter, sphere.color) == (POINT_DIAMETER, EFFECTOR_COLOR)
    (cables,) = entities["cables"].lines
    np.testing.assert_array_equal(cables.points[1::2], np.tile(P, (4, 1)))  # no turn to show
    with pytest.raises(ValueError, match="3 tensions for a robot with 4 cables"):
        effector_entities(POINT, P, None, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="5 real tensions for a robot with 4 cables"):
        SceneState(POINT).on_tensions(np.ones(4), np.ones(5))


def test_scene_state_takes_the_orientation_and_foxglove_gets_the_cube():
    scene = SceneState(BOX)
    scene.on_state(0.0, P)
    scene.on_orientation(2 * Q)
    scene.on_tensions([0.0, 5.0, 5.0, 5.0], [0.0, 5.0, 5.0, 5.0])
    data = scene_update(scene.entities(), 1_000_000_000, "world").encode()
    decoded = decode_protobuf(SceneUpdate.get_schema().data, "foxglove.SceneUpdate", data)
    by_id = {e.id: e for e in decoded.entities}
    (cube,) = by_id["end_effector"].cubes
    assert not by_id["end_effector"].spheres
    w, x, y, z = Q / np.linalg.norm(Q)
    q = cube.pose.orientation
    np.testing.assert_allclose([q.w, q.x, q.y, q.z], [w, x, y, z])
    assert (cube.pose.position.x, cube.pose.position.y, cube.pose.position.z) == tuple(P)
    np.testing.assert_allclose([cube.size.x, cube.size.y, cube.size.z], [0.1, 0.2, 0.3])
    taut, loose = by_id["cables"].lines
    assert len(taut.points) == 6 and taut.thickness == pytest.approx(CABLE_THICKNESS)
    assert loose.thickness == pytest.approx(SLACK_THICKNESS) and len(loose.points) > 20
    assert {(c.r, c.g, c.b, c.a) for c in loose.colors} == {SLACK_COLOR}
    corner = P + rotation_matrix(Q) @ CORNERS[1]
    np.testing.assert_allclose([taut.points[1].x, taut.points[1].y, taut.points[1].z], corner)
    with pytest.raises(ValueError, match="orientation must be 4 finite numbers"):
        scene.on_orientation(np.zeros(4))


def test_rviz_markers_of_a_turned_box_and_a_slack_cable():
    array = markers(BOX, P, "world", Time(sec=3), Q, [0.0, 5.0, 5.0, 5.0],
                    [0.0, 5.0, 5.0, 5.0])
    by_ns = {m.ns: m for m in array.markers}
    assert set(by_ns) == {"cables", "end_effector", "exit_points", "slack_cables"}
    assert len({(m.ns, m.id) for m in array.markers}) == 4
    assert all(m.header.frame_id == "world" and m.header.stamp.sec == 3 for m in array.markers)
    box = by_ns["end_effector"]
    assert box.type == Marker.CUBE and box.action == Marker.ADD
    o = box.pose.orientation
    np.testing.assert_allclose([o.w, o.x, o.y, o.z], Q / np.linalg.norm(Q))
    assert (box.scale.x, box.scale.y, box.scale.z) == (0.1, 0.2, 0.3)
    cables, loose = by_ns["cables"], by_ns["slack_cables"]
    assert cables.type == loose.type == Marker.LINE_LIST
    ends = attachment_points_world(P, Q, np.array(CORNERS))
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in cables.points[1::2]], ends[1:])
    assert len(cables.colors) == len(cables.points) == 6
    assert loose.action == Marker.ADD and loose.scale.x == SLACK_THICKNESS
    assert cables.scale.x == CABLE_THICKNESS
    assert {(c.r, c.g, c.b, c.a) for c in loose.colors} == {SLACK_COLOR}
    first, last = loose.points[0], loose.points[-1]
    np.testing.assert_allclose([first.x, first.y, first.z], BOX.anchors[0])
    np.testing.assert_allclose([last.x, last.y, last.z], ends[0], atol=1e-12)
    # none slack: the slack marker is deleted (RViz keeps a marker until told otherwise)
    taut = {m.ns: m for m in markers(BOX, P, "world", Time(), Q, np.full(4, 5.0),
                                      np.full(4, 5.0)).markers}
    assert taut["slack_cables"].action == Marker.DELETE and len(taut["cables"].points) == 8


def test_rviz_markers_of_a_point_end_effector_as_before():
    by_ns = {m.ns: m for m in markers(POINT, P, "world", Time()).markers}
    sphere = by_ns["end_effector"]
    assert sphere.type == Marker.SPHERE and sphere.pose.orientation.w == 1.0
    assert sphere.scale.x == sphere.scale.y == sphere.scale.z == POINT_DIAMETER
    assert (sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z) == tuple(P)
    cables = by_ns["cables"]
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in cables.points[0::2]],
                                  POINT.anchors)
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in cables.points[1::2]],
                                  np.tile(P, (4, 1)))
    assert by_ns["slack_cables"].action == Marker.DELETE
    assert len(by_ns["exit_points"].points) == 4
    with pytest.raises(ValueError, match="3 cable tensions for a robot with 4 cables"):
        markers(POINT, P, "world", Time(), None, [1.0, 2.0, 3.0])


def test_plant_markers_draw_what_the_plant_holds():
    plant = MujocoPlant(BOX)
    plant.reset(P[None], orientation=QZ90)
    plant.step(np.array([[0.0, 5.0, 5.0, 5.0]]), 1e-3)
    np.testing.assert_allclose(plant.cable_tensions[0], [0.0, 5.0, 5.0, 5.0], atol=1e-9)
    by_ns = {m.ns: m for m in plant_markers(BOX, plant, "world", Time()).markers}
    np.testing.assert_allclose([(c.r, c.g, c.b) for c in by_ns["cables"].colors[0::2]],
                               [tension_color(5.0, 0.0, 15.0)[:3]] * 3, atol=1e-7)
    o = by_ns["end_effector"].pose.orientation
    np.testing.assert_allclose([o.w, o.x, o.y, o.z], plant.orientation[0])
    assert by_ns["slack_cables"].action == Marker.ADD  # cable 0 carries nothing
    np.testing.assert_allclose(
        [[p.x, p.y, p.z] for p in by_ns["cables"].points[1::2]],
        plant.data[0].site_xpos[plant.cable.attach_sites][1:], atol=1e-12)
    point = make_plant(POINT, 1, "fine")
    point.reset(P[None])
    point.step(np.array([[2.0, 3.0, 4.0, 5.0]]), 1e-2)
    by_ns = {m.ns: m for m in plant_markers(POINT, point, "world", Time()).markers}
    assert by_ns["end_effector"].type == Marker.SPHERE
    assert by_ns["slack_cables"].action == Marker.DELETE
    np.testing.assert_allclose([(c.r, c.g, c.b) for c in by_ns["cables"].colors[0::2]],
                               [tension_color(t, 0.0, 15.0)[:3] for t in (2.0, 3.0, 4.0, 5.0)],
                               atol=1e-7)  # ColorRGBA is float32
    assert isinstance(effector_entities(BOX, P)[1].boxes[0], Box)
