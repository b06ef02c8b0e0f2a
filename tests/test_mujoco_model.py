"""The MuJoCo model built from a robot YAML: the optional mechanics fields, their errors, the
model's structure, and the transmission's physics (slack cables, drum inertia, damping)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.mujoco_model import build_model
from cdpr_ros.model.mujoco_plant import MujocoPlant, tilt_of
from cdpr_ros.model.robot import RobotDescription, load_robot

CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
BOX = {"size": [0.1, 0.1, 0.1], "attachments": CORNERS}
DRUMS = {"drum_inertia": 1e-4, "cable_stiffness": 2e4}


def robot_with(**sections) -> RobotDescription:
    data = load_robot().to_dict()
    data.update(sections)
    return RobotDescription.from_dict(data)


def test_a_yaml_without_the_sections_is_the_point_mass():
    robot = load_robot()
    assert robot.mechanics.is_point_mass
    assert "end_effector" not in robot.to_dict() and "transmission" not in robot.to_dict()
    box = robot_with(end_effector=BOX, transmission={"pulleys": True, **DRUMS})
    again = RobotDescription.from_dict(box.to_dict())
    assert np.array_equal(again.mechanics.end_effector.attachments, np.array(CORNERS))
    assert again.mechanics.transmission == box.mechanics.transmission
    # a solid box's inertia by default: m (b^2 + c^2) / 12
    assert box.mechanics.end_effector.principal_inertia(1.0) == pytest.approx([0.02 / 12] * 3)


@pytest.mark.parametrize("sections, message", [
    ({"end_effector": {"size": [0.1, 0.1]}}, r"'end_effector.size' must be a list of 3"),
    ({"end_effector": {"size": [0.1, 0.1, -0.1]}}, r"'end_effector.size' must be positive"),
    ({"end_effector": {"attachments": CORNERS[:3]}}, r"one point per cable \(4\)"),
    ({"end_effector": {"size": [0.05, 0.05, 0.05], "attachments": CORNERS}},
     r"attachments' \[0, 1, 2, 3\] lie outside the box"),
    ({"end_effector": {"shape": "box"}}, r"unknown keys in 'end_effector': \['shape'\]"),
    ({"transmission": {"drum_inertia": 1e-4}}, r"needs 'transmission.cable_stiffness'"),
    ({"transmission": {"cable_stiffness": 1e4}}, r"needs 'transmission.drum_inertia' > 0"),
    ({"transmission": {"pulleys": "yes"}}, r"'transmission.pulleys' must be true or false"),
    ({"transmission": {"drum_inertia": -1.0}}, r"'transmission.drum_inertia' must be finite"),
    ({"transmission": {"drum_inertia": 1e-4, "cable_stiffness": "2.0e4"}},
     r"'transmission.cable_stiffness' must be a number, got '2.0e4' \(YAML 1.1 reads"),
])
def test_bad_mechanics_are_named(sections, message):
    with pytest.raises(ValueError, match=message):
        robot_with(**sections)


def test_the_model_has_one_tendon_and_motor_per_cable_from_its_exit_point():
    robot = robot_with(end_effector=BOX)
    cable = build_model(robot)
    model = cable.model
    assert (model.ntendon, model.nu, model.nq) == (4, 4, 7)
    assert np.all(model.actuator_ctrlrange[cable.actuators] == [0.0, 15.0])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for i, anchor in enumerate(robot.anchors):
        assert np.allclose(data.site_xpos[model.site(f"exit{i}").id], anchor)
        assert np.allclose(data.site_xpos[cable.attach_sites[i]],
                           data.xpos[cable.body] + CORNERS[i])
    pulleys = build_model(robot_with(end_effector=BOX, transmission={"pulleys": True}))
    assert pulleys.model.geom(f"pulley{0}").size[0] == pytest.approx(robot.pulley_radius)
    drums = build_model(robot_with(transmission=DRUMS))
    assert drums.model.nq == 7 + 4 and drums.free_length is not None
    assert drums.model.body_mass[drums.model.body("drum0").id] == pytest.approx(1e-4 / 0.05**2)


def test_tensions_at_the_end_effector_are_the_commands_with_an_ideal_transmission():
    robot = load_robot()
    plant = MujocoPlant(robot, 1)
    start = np.array([[0.2, 0.1, 1.2]])
    plant.reset(start)
    t = static_tensions(robot, start)
    plant.step(t, 0.1)
    assert np.allclose(plant.cable_tensions, t)
    assert np.allclose(plant.position, start, atol=1e-6)  # the static tensions hold it
    assert np.allclose(plant.cable_lengths[0], np.linalg.norm(robot.anchors - plant.position[0],
                                                              axis=1))


def test_an_elastic_cable_pulls_when_stretched_and_carries_nothing_when_slack():
    plant = MujocoPlant(robot_with(transmission=DRUMS), 1)
    plant.reset(np.array([[0.0, 0.0, 1.2]]))
    assert np.allclose(plant.cable_tensions, 0.0)  # reset: just taut
    cable, data, model = plant.cable, plant.data[0], plant.models[0]
    assert cable.drum_qpos is not None
    data.qpos[cable.drum_qpos[0]] += 1e-3  # the drum winds 1 mm in: the cable stretches
    data.qpos[cable.drum_qpos[1]] -= 1e-2  # 1 cm out: slack
    mujoco.mj_forward(model, data)
    plant._read(0)
    assert plant.cable_tensions[0, 0] == pytest.approx(2e4 * 1e-3)
    assert plant.cable_tensions[0, 1] == 0.0
    # the end effector feels the stretched cable's 20 N towards its exit point, and nothing
    # of the slack one
    towards = load_robot().anchors[0] - plant.position[0]
    assert np.allclose(data.qfrc_passive[cable.qvel:cable.qvel + 3],
                       20.0 * towards / np.linalg.norm(towards))


def test_a_drum_with_inertia_delays_the_tension_it_is_commanded():
    robot = robot_with(transmission={**DRUMS, "cable_damping": 5.0})
    plant = MujocoPlant(robot, 1)
    start = np.array([[0.0, 0.0, 1.2]])
    plant.reset(start)
    t = static_tensions(robot, start)
    plant.step(t, 0.001)
    assert np.all(plant.cable_tensions[0] < 0.9 * t[0])  # a step of 1 ms: not yet there
    seen = []
    for _ in range(200):
        plant.step(t, 0.005)
        seen.append(plant.cable_tensions[0].copy())
    assert np.allclose(np.mean(seen[-100:], axis=0), t[0], rtol=0.02)  # damped: it settles
    assert np.all(np.array(seen) >= 0.0)


def test_mass_error_and_per_robot_mass_change_the_model_of_those_robots_only():
    robot = load_robot()
    heavy = MujocoPlant(robot, 2, realism=Realism(mass_error=0.2))
    assert heavy.models[0].body_mass[heavy.cable.body] == pytest.approx(1.2)
    heavy.scale_mass(np.array([0.5]), mask=np.array([False, True]))
    assert heavy.models[0].body_mass[heavy.cable.body] == pytest.approx(1.2)
    assert heavy.models[1].body_mass[heavy.cable.body] == pytest.approx(0.6)
    assert heavy.cable.model.body_mass[heavy.cable.body] == pytest.approx(1.0)


def test_a_box_tied_at_its_top_corners_tilts_under_point_mass_tensions():
    """What the point-mass model does not see: the moments of the four tensions about the
    box's centre set its orientation (measured: 33 degrees at (0.5, 0, 1))."""
    robot = robot_with(end_effector=BOX)
    plant = MujocoPlant(robot, 1)
    start = np.array([[0.5, 0.0, 1.0]])
    plant.reset(start)
    t = static_tensions(robot, start)
    tilt = []
    for _ in range(50):
        plant.step(t, 0.1)
        tilt.append(np.degrees(plant.tilt[0]))
    assert max(tilt) > 20.0
    assert tilt_of(np.array([1.0, 0.0, 0.0, 0.0])) == 0.0
