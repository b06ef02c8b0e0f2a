"""box_model_based_controller over real DDS: its state is cdpr/odometry (the box's
orientation), and a lockstep graph on the MuJoCo box equals the offline run to 1e-9 m."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import Odometry

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.box_model_based import BoxModelBasedController
from cdpr_ros.model.mujoco_plant import MujocoPlant, tilt_of
from cdpr_ros.model.robot import load_robot
from cdpr_ros.nodes.box_model_based_controller import measured_body
from cdpr_ros.orchestration.graph import wait_until
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.ros.conversions import stamp_to_ns
from cdpr_ros.ros.odometry import odometry, pose_of
from cdpr_ros.simulation.steppers import LockstepStepper
from tests.test_graph import CIRCLE_START, DEEP, node

ROBOT_NAME = "cdpr4_box_elastic"
ROBOT = load_robot(ROBOT_NAME)
STEP_NS = 10**8  # 10 Hz


def test_the_state_read_from_odometry_is_the_plants():
    """Odometry's child-frame twist turned back: the parent-frame velocity and angular
    velocity the controller models (to rounding)."""
    quat = np.array([0.9, 0.1, -0.3, 0.2])
    quat /= np.linalg.norm(quat)
    p, v, w = np.array([0.4, -0.1, 1.2]), np.array([0.2, -0.5, 0.1]), np.array([1.0, 0.3, -2.0])
    state = measured_body(odometry(7, "world", p, v, quat, w))
    assert np.array_equal(state.position, p) and np.array_equal(state.orientation, quat)
    np.testing.assert_allclose(state.velocity, v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(state.angular_velocity, w, rtol=0, atol=1e-15)


def offline_box_circle(n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The box controller on the circle at 10 Hz, on the MuJoCo box as the lockstep sim
    steps it (upright at the start, as sim_node puts it): positions and tilts (rad) at the
    control instants."""
    traj = make_timed("circle")
    plant = MujocoPlant(ROBOT, 1)
    stepper = LockstepStepper(plant, STEP_NS, 1.0, 0.0)
    stepper.reset(np.asarray(CIRCLE_START))
    ctrl = BoxModelBasedController(ROBOT)
    positions, tilts = [plant.position[0].copy()], [float(plant.tilt[0])]
    for k in range(n_steps):
        ref = traj.sample(k * 0.1)
        state = State(plant.position[0].copy(), plant.velocity[0].copy(),
                      plant.orientation[0].copy(), plant.angular_velocity[0].copy())
        cmd = ctrl.compute(state, Setpoint(ref.position, ref.velocity, ref.acceleration), 0.1)
        assert stepper.on_command(stepper.check(cmd).tensions, k * STEP_NS, 0.0)
        positions.append(plant.position[0].copy())
        tilts.append(float(plant.tilt[0]))
    return np.array(positions), np.array(tilts)


@pytest.mark.ros
def test_lockstep_box_graph_equals_the_offline_run(graph, client):
    """sim_node (plant:=mujoco, the box on elastic cables, lockstep) + box_model_based_controller
    (state from cdpr/odometry) + trajectory_publisher: every pose equals the offline run's to
    1e-9 m, the box upright near its rest (on the point-mass controllers this box turns over
    on the spirals: results/mujoco_table.md)."""
    odom = client.collect(Odometry, "cdpr/odometry", DEEP)
    node(graph, "sim_node", params={
        "plant": "mujoco", "robot": ROBOT_NAME, "initial_position": CIRCLE_START,
        "lockstep": True, "control_period": 0.1, "expected_command_period": 0.1,
        "marker_rate": 0.0})
    node(graph, "box_model_based_controller", params={
        "robot": ROBOT_NAME, "control_rate": 10.0, "trigger": "state", "use_sim_time": True})
    node(graph, "trajectory_publisher", params={
        "trajectory": "circle", "mode": "timed", "running": False, "sync_to_state": True,
        "use_sim_time": True})
    wait_until(lambda: len(odom) > 0, 30, "first odometry", graph)
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    traj = make_timed("circle")
    n = int(round((traj.duration + 2.0) / 0.1))
    offline, tilts = offline_box_circle(n)
    wait_until(lambda: max((stamp_to_ns(m.header.stamp) for _, m in list(odom)), default=0)
               >= n * STEP_NS, 90, "the circle in lockstep", graph)
    by_stamp = {stamp_to_ns(m.header.stamp): m for _, m in list(odom)}
    got = np.array([pose_of(by_stamp[k * STEP_NS])[0] for k in range(n + 1)])
    np.testing.assert_allclose(got, offline, rtol=0, atol=1e-9)
    over_dds = np.array([tilt_of(pose_of(by_stamp[k * STEP_NS])[1]) for k in range(n + 1)])
    np.testing.assert_allclose(over_dds, tilts, rtol=0, atol=1e-6)
    refs = np.array([traj.sample(k * 0.1).position for k in range(n + 1)])
    rms = float(np.sqrt(np.mean(np.sum((got - refs) ** 2, axis=1))))
    settled = np.degrees(over_dds[20:].max())  # after 2 s
    print(f"lockstep box circle: RMS {rms * 1e3:.3f} mm, tilt at most "
          f"{np.degrees(over_dds.max()):.1f} deg, after 2 s {settled:.1f} deg")
    # measured: RMS 0.35 mm; tilt 26.4 deg in the first periods (an upright start swings to
    # the 17.2 deg rest there), then 17.2 deg at most (the rest on the circle: 15-17 deg); a
    # point-mass controller on this box: 1.5-2.2 mm, 73-76 deg
    assert rms < 1e-3 and np.degrees(over_dds.max()) < 35.0 and settled < 20.0
