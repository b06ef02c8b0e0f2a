"""The box controller (cdpr_ros.control.box_model_based) on the MuJoCo box: it keeps the box
at its rest where the point-mass model-based controller turns it over."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.box_model_based import BoxGains, BoxModelBasedController, MujocoPaths
from cdpr_ros.evaluation.box_statics_table import GEOMETRIES, box_robot
from cdpr_ros.evaluation.box_tracking import run_box_timed
from cdpr_ros.evaluation.protocols import PlantTask, plant_for, run_timed, run_waypoints
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.box_statics import exp_so3, wrench_matrix
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.rl.task import TaskConfig

FULL = {"pulleys": True, "drum_inertia": 1e-4, "cable_stiffness": 2e4, "cable_damping": 5.0}


def full_box(geometry: str) -> RobotDescription:
    data = box_robot(GEOMETRIES[geometry][1]).to_dict()
    data["transmission"] = dict(FULL)
    return RobotDescription.from_dict(data)


def short_move() -> object:
    return make_timed("point", period=2.0, start=np.array([0.0, 0.0, 1.0]),
                      goal=np.array([0.3, 0.2, 1.0]))


def test_corner_box_in_the_full_model_stays_at_its_rest() -> None:
    robot = full_box("corners_top")
    box = run_box_timed(BoxModelBasedController(robot, cable_paths="mujoco"), robot,
                        short_move(), settle_s=1.0).summary()
    # measured: rms 0.96 mm, max 2.1 mm, at most 2.4 deg from the rest, no slack; the move's
    # 0.5 m/s^2 moves the rest itself by about 3 deg
    assert not box["turned_over"] and box["slack_samples"] == 0
    assert box["rms_mm"] < 1.5 and box["rest_angle_max_deg"] < 3.5
    point = run_box_timed(make_controller("model_based", robot, 0.1), robot, short_move(),
                          settle_s=1.0).summary()
    assert point["rest_angle_max_deg"] > 2 * box["rest_angle_max_deg"]  # measured 9.7 deg


def test_eye_bolt_leans_only_with_the_acceleration() -> None:
    robot = full_box("eye_bolt")
    run = run_box_timed(BoxModelBasedController(robot, cable_paths="mujoco"), robot,
                        short_move(), settle_s=1.0).summary()
    # measured: rms 1.04 mm, tilt at most 4.8 deg (atan(0.52 / 9.81) = 3.0 deg of lean);
    # the point-mass controller swings it to 9.2 deg (spherical pulleys, damping from the
    # cables' speeds now)
    assert not run["turned_over"] and run["slack_samples"] == 0
    assert run["rms_mm"] < 1.5 and run["tilt_max_deg"] < 6.0
    point = run_box_timed(make_controller("model_based", robot, 0.1), robot, short_move(),
                          settle_s=1.0).summary()
    assert point["tilt_max_deg"] > 1.5 * run["tilt_max_deg"]


def test_mujoco_paths_are_the_straight_lines_without_pulleys() -> None:
    robot = box_robot(GEOMETRIES["corners_top"][1])
    paths = MujocoPaths(robot)
    p, rot = np.array([0.3, -0.2, 1.1]), exp_so3(np.array([0.2, -0.1, 0.3]))
    assert np.allclose(paths.wrench_matrix(p, rot),
                       wrench_matrix(robot.anchors, p, rot,
                                     robot.mechanics.end_effector.attachment_points(4)),
                       atol=1e-12)


def test_needs_the_orientation_and_checks_its_arguments() -> None:
    robot = box_robot(GEOMETRIES["corners_top"][1])
    ctrl = make_controller("box_model_based", robot, 0.1)
    sp = Setpoint(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="orientation"):
        ctrl.compute(State(np.array([0.0, 0.0, 1.0]), np.zeros(3)), sp, 0.1)
    t = ctrl.compute(State(np.array([0.0, 0.0, 1.0]), np.zeros(3),
                           np.array([1.0, 0, 0, 0]), np.zeros(3)), sp, 0.1)
    assert t.shape == (4,) and np.all((t >= 0) & (t <= robot.tension_max))
    with pytest.raises(ValueError, match="cable_paths"):
        BoxModelBasedController(robot, cable_paths="bent")
    with pytest.raises(ValueError, match="q_rot"):
        BoxGains(q_rot=-1.0)


def test_integral_action_takes_out_a_mass_error() -> None:
    """The box 20 % heavier than the model: the LQI's integral brings the error to zero
    (without it, the LQR's stiffness leaves the weight's share)."""
    robot = full_box("corners_top")
    run = run_timed(BoxModelBasedController(robot), robot, short_move(), 0.1, "mujoco",
                    settle_s=4.0, realism=Realism(mass_error=0.2))
    errors = np.linalg.norm(run.positions - run.references, axis=1)
    assert not run.body["turned_over"]
    assert errors[-5:].max() < 0.5e-3, errors[-5:]  # measured 0.08 mm; no integral: 29 mm


def test_a_waypoint_far_away_is_approached_upright() -> None:
    """A waypoint 0.3 m away (the paper's protocol jumps the reference): the error the gain
    sees is bounded, so the tensions stay in range and the box neither turns over nor goes
    slack, and it gets there."""
    robot = full_box("corners_top")
    points = np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 1.1]])
    config = TaskConfig(dt=0.1, max_steps=60)
    task = PlantTask(plant_for(robot, "mujoco", config.physics_dt, Realism(), 1), robot,
                     config)
    run = run_waypoints(BoxModelBasedController(robot), robot, points, config, task=task)
    body = run.body
    # measured: reached in 19 steps, tilt at most 17.1 deg, no slack; the gain on the whole
    # 0.32 m error: a cable slack in each of its 4 steps, 35.2 deg
    assert not body["turned_over"] and body["slack_periods"] == 0, body
    assert body["tilt_max_deg"] < 25.0 and run.reached == 1
