"""sim_node on the MuJoCo plant (``plant:=mujoco``) over real DDS, and its odometry.

Real time with the real pid_controller and trajectory_publisher tracks the circle as the
offline run on MuJoCo does; lockstep equals the offline run to 1e-9 m; ``cdpr/odometry``
carries the box's orientation (the tilt seen over DDS is the plant's). The odometry's message
building (:mod:`cdpr_ros.ros.odometry`) is checked against MuJoCo's own rotation.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import CableForces, EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry

from cdpr_ros.cli.demo import build_parser
from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.mujoco_plant import MujocoPlant, tilt_of
from cdpr_ros.model.plants import make_plant
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.orchestration.demo import sim_plant_params
from cdpr_ros.orchestration.graph import wait_until
from cdpr_ros.reference.trajectories import TimedTrajectory, make_timed
from cdpr_ros.ros.contract import COMMAND_QOS, ODOMETRY_CHILD_FRAME
from cdpr_ros.ros.conversions import ns_to_stamp, stamp_to_ns, xyz
from cdpr_ros.ros.odometry import body_twist, odometry, pose_of, rotation_matrix
from cdpr_ros.safety.tilt import angular_acceleration_bound, overshoot_bound
from cdpr_ros.simulation.steppers import TILT_CHECK_PERIOD, LockstepStepper
from tests.test_graph import DEEP, live_pid_circle, node, pid_graph, sim_counts
from tests.test_mujoco_mjcf import FULL, authors_spec, mapping_for

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_robot()
STEP_NS = 10**8  # 10 Hz
BOX = {"size": [0.1, 0.1, 0.1],
       "attachments": [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05],
                       [-0.05, 0.05, 0.05]]}


def offline_circle(traj: TimedTrajectory, n_steps: int, max_latency: float = 0.0,
                   seed: int = 0) -> np.ndarray:
    """PID on ``traj`` at 10 Hz on a MuJoCo plant as the lockstep sim steps it (each command
    held one period from the state it was computed from; with ``max_latency``, the previous
    command held ``U(0, max_latency)`` first): the positions at the control instants."""
    plant = MujocoPlant(ROBOT, 1)
    stepper = LockstepStepper(plant, STEP_NS, 1.0, 0.0)
    stepper.reset(traj.sample(0.0).position)
    ctrl = PIDController(ROBOT, load_gains(None, 0.1))
    late = np.random.default_rng(seed).uniform(0.0, max_latency, n_steps)
    positions = [plant.position[0].copy()]
    for k in range(n_steps):
        ref = traj.sample(k * 0.1)
        p, v = plant.observe()
        cmd = ctrl.compute(State(p[0], v[0]),
                           Setpoint(ref.position, ref.velocity, ref.acceleration), 0.1)
        if late[k] > 0.0:
            plant.step(plant.applied.copy(), float(late[k]))
            plant.step(np.asarray(cmd)[None], 0.1 - float(late[k]))
        else:
            assert stepper.on_command(stepper.check(cmd).tensions, k * STEP_NS, 0.0)
        positions.append(plant.position[0].copy())
    return np.array(positions)


def rms_against(traj: TimedTrajectory, positions: np.ndarray) -> float:
    refs = np.array([traj.sample(k * 0.1).position for k in range(len(positions))])
    return float(np.sqrt(np.mean(np.sum((positions - refs) ** 2, axis=1))))


# ------------------------------------------------------------------ odometry, no DDS
def test_rotation_is_mujocos_and_the_twist_is_in_the_child_frame():
    robot = RobotDescription.from_dict(load_robot().to_dict() | {"end_effector": BOX})
    plant = MujocoPlant(robot, 1)
    start = np.array([0.1, 0.05, 1.0])
    plant.reset(start[None])
    for _ in range(4):  # the point-mass tensions on the box: it rocks (a few degrees)
        plant.step(static_tensions(robot, start)[None], 0.1)
    quat, omega = plant.orientation[0], plant.angular_velocity[0]
    assert np.degrees(plant.tilt[0]) > 3.0
    want = np.zeros(9)
    mujoco.mju_quat2Mat(want, quat)
    np.testing.assert_allclose(rotation_matrix(quat), want.reshape(3, 3), atol=1e-12)
    linear, angular = body_twist(quat, plant.velocity[0], omega)
    c = plant.cable
    np.testing.assert_allclose(angular, plant.data[0].qvel[c.qvel + 3:c.qvel + 6], atol=1e-12)
    np.testing.assert_allclose(linear, want.reshape(3, 3).T @ plant.velocity[0], atol=1e-12)
    msg = odometry(1_500_000_000, "world", plant.position[0], plant.velocity[0], quat, omega,
                   position_std=0.002)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", ODOMETRY_CHILD_FRAME)
    p, q = pose_of(msg)
    assert np.array_equal(p, plant.position[0]) and np.array_equal(q, quat)
    assert np.array_equal(xyz(msg.twist.twist.angular), angular)
    assert np.array_equal(xyz(msg.twist.twist.linear), linear)
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)
    assert np.allclose(np.diag(cov), [4e-6] * 3 + [0.0] * 3) and np.sum(cov) == pytest.approx(
        12e-6)
    assert not np.any(msg.twist.covariance)


def test_a_point_mass_has_identity_orientation_and_its_world_velocity():
    v = np.array([0.1, -0.2, 0.3])
    msg = odometry(0, "world", np.array([0.5, 0.0, 1.0]), v)
    assert pose_of(msg)[1].tolist() == [1.0, 0.0, 0.0, 0.0]
    assert np.array_equal(xyz(msg.twist.twist.linear), v)
    assert not np.any(xyz(msg.twist.twist.angular))


# ------------------------------------------------------------- make demo PLANT=mujoco
def test_make_demo_passes_the_plant_to_the_demo():
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    for extra, want in (([], "--plant point"), (["PLANT=mujoco"], "--plant mujoco")):
        dry = subprocess.run(["make", "-n", "--no-print-directory", "demo", *extra], cwd=ROOT,
                             env=env, capture_output=True, text=True, check=True)
        line = next(x for x in dry.stdout.splitlines() if "cdpr_ros.cli.demo" in x)
        assert line.split("cdpr_ros.cli.demo", 1)[1].split() == want.split(), line
    assert build_parser().parse_args(["--plant", "mujoco"]).plant == "mujoco"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--plant", "fine"])


def test_the_demo_hands_its_plant_to_sim_node_only():
    assert sim_plant_params("sim", "point", "") == {}
    assert sim_plant_params("sim", "mujoco", "") == {"plant": "mujoco"}
    assert sim_plant_params("sim", "mujoco", "map.yaml") == {"plant": "mujoco",
                                                             "mujoco_model": "map.yaml"}
    errors = {("servo", "mujoco", ""): "plant mujoco is sim_node's: the servo robot side",
              ("sim", "point", "map.yaml"): "a MuJoCo model (map.yaml) needs plant mujoco",
              ("sim", "fine", ""): "plant 'fine': expected one of point, mujoco"}
    for args, message in errors.items():
        with pytest.raises(ValueError, match=re.escape(message)):
            sim_plant_params(*args)


# ---------------------------------------------------------------------- over DDS
def test_lockstep_graph_on_mujoco_equals_the_offline_run(graph, client):
    """sim_node (plant:=mujoco, lockstep) + pid_controller + trajectory_publisher: every state
    equals the offline MuJoCo run to 1e-9 m, and each odometry has its state's stamp and
    position."""
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    odom = client.collect(Odometry, "cdpr/odometry", DEEP)
    pid_graph(graph, lockstep=True, extra_sim={"plant": "mujoco"})
    wait_until(lambda: len(states) > 0, 30, "first state", graph)
    assert client.get_parameters("sim_node", ["plant"], timeout=30.0) == ["mujoco"]
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    traj = make_timed("circle")
    n = int(round((traj.duration + 2.0) / 0.1))
    offline = offline_circle(traj, n)
    wait_until(lambda: max((stamp_to_ns(m.header.stamp) for _, m in states), default=0)
               >= (n + 1) * STEP_NS, 60, "the circle in lockstep", graph)
    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in states}
    got = np.array([by_stamp[k * STEP_NS] for k in range(n + 1)])
    np.testing.assert_allclose(got, offline, rtol=0, atol=1e-9)
    odom_at = {stamp_to_ns(m.header.stamp): m for _, m in list(odom)}
    for k in range(n + 1):
        p, q = pose_of(odom_at[k * STEP_NS])
        assert np.array_equal(p, by_stamp[k * STEP_NS]), k
        np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-9)  # a point: no torque
    print(f"lockstep MuJoCo circle RMS {rms_against(traj, got) * 1e3:.3f} mm")


REAL_TIME_LATENCY_S = 0.01
"""The bound of test_graph's real-time test, with MuJoCo offline runs on both sides: real time
adds up to one state period (10 ms at 100 Hz) between the state a command is computed from and
the command taking effect (delivery and compute ~1 ms), so the live RMS lies between 0.9 x the
offline run's (the test's subscriber may miss up to 20 % of the instants it scores) and the
offline run's with every command U(0, 10 ms) late (seed 0). Measured on 2 shared cores at load
average 7-10: live 0.601 and 0.666 mm against 0.491 mm offline and 0.990 mm at 10 ms late
(test_graph's fine-plant run beside them: 0.610 and 0.686 mm); two runs at load ~9.5 counted 3
gaps each (0.935 and 1.047 mm): a starved sim, which the gap check names rather than the
bound."""


def test_real_time_mujoco_sim_tracks_the_circle_with_pid(graph, client):
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    live, traj, duration = live_pid_circle(graph, client, extra_sim={"plant": "mujoco"})
    n = int(round(duration / 0.1))
    offline = rms_against(traj, offline_circle(traj, n))
    late = rms_against(traj, offline_circle(traj, n, max_latency=REAL_TIME_LATENCY_S))
    print(f"real-time MuJoCo RMS {live * 1e3:.3f} mm, offline {offline * 1e3:.3f} mm, "
          f"{REAL_TIME_LATENCY_S * 1e3:g} ms late {late * 1e3:.3f} mm")
    assert 0.9 * offline <= live <= late, (live, offline, late)
    # the state says MuJoCo's own cable lengths and real tensions (not the command's)
    last = states[-1][1]
    assert len(last.cable_lengths) == len(last.tensions) == ROBOT.n_cables


def held_in_lockstep(graph, client, params: dict, tensions: np.ndarray, steps: int
                     ) -> tuple[dict[int, Odometry], dict[int, EndEffectorState]]:
    """sim_node (``plant:=mujoco``, lockstep at 10 Hz, ``params``) sent ``tensions`` for
    each of ``steps`` periods by this test: its odometry and states by stamp (ns)."""
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    odom = client.collect(Odometry, "cdpr/odometry", DEEP)
    node(graph, "sim_node", params={"plant": "mujoco", "lockstep": True, "control_period": 0.1,
                                    "lockstep_timeout": 30.0, "marker_rate": 0.0, **params})
    pub = client.publisher(CableForces, "cdpr/cable_forces", COMMAND_QOS)
    wait_until(lambda: pub.get_subscription_count() > 0 and len(odom) > 0, 30, "sim", graph)
    time.sleep(1.0)  # our writer sees the match before the sim's reader does: give it time
    for k in range(steps):
        msg = CableForces(tensions=tensions.tolist(), controller="probe")
        msg.header.stamp = ns_to_stamp(k * STEP_NS, Time)
        pub.publish(msg)
        wait_until(lambda k=k: any(stamp_to_ns(m.header.stamp) == (k + 1) * STEP_NS
                                   for _, m in list(odom)), 10, f"step {k + 1}", graph)
    return ({stamp_to_ns(m.header.stamp): m for _, m in list(odom)},
            {stamp_to_ns(m.header.stamp): m for _, m in list(states)})


def test_odometry_carries_the_box_orientation(graph, client, tmp_path):
    """A box with its cables at the corners, held by the point-mass static tensions, rocks;
    what cdpr/odometry says each period is the plant's orientation (same tilt), twist and the
    state's stamp; the state's lengths and tensions are MuJoCo's cable lengths and real
    tensions."""
    robot_file = tmp_path / "box.yaml"
    robot_file.write_text(yaml.safe_dump(load_robot().to_dict() | {"end_effector": BOX}))
    robot = load_robot(robot_file)
    start = np.array([0.1, 0.05, 1.0])
    tensions = static_tensions(robot, start)
    steps = 8
    odom_at, state_at = held_in_lockstep(
        graph, client, {"robot": str(robot_file), "initial_position": start.tolist()},
        tensions, steps)
    plant = MujocoPlant(robot, 1)
    plant.reset(start[None])
    tilts = []
    for k in range(steps + 1):
        if k:
            plant.step(tensions[None], 0.1)
        msg, state = odom_at[k * STEP_NS], state_at[k * STEP_NS]
        p, q = pose_of(msg)
        tilts.append(float(np.degrees(tilt_of(q))))
        np.testing.assert_allclose(q, plant.orientation[0], rtol=0, atol=1e-12)
        assert tilt_of(q) == pytest.approx(plant.tilt[0], abs=1e-12)
        assert np.array_equal(p, xyz(state.position))
        linear, angular = body_twist(plant.orientation[0], plant.velocity[0],
                                     plant.angular_velocity[0])
        np.testing.assert_allclose(xyz(msg.twist.twist.linear), linear, atol=1e-12)
        np.testing.assert_allclose(xyz(msg.twist.twist.angular), angular, atol=1e-12)
        np.testing.assert_allclose(state.cable_lengths, plant.cable_lengths[0], atol=1e-12)
        np.testing.assert_allclose(state.tensions, plant.cable_tensions[0], atol=1e-12)
        assert (msg.header.frame_id, msg.child_frame_id) == ("world", ODOMETRY_CHILD_FRAME)
    print(f"box tilt over DDS (deg): {np.round(tilts, 2).tolist()}")
    assert max(tilts) > 3.0  # it did turn: an identity orientation would fail above


def test_a_users_mjcf_runs_behind_sim_node(graph, client, tmp_path):
    """mujoco_model: a mapping to an MJCF of the authors' shape (box, two pulleys and a
    slider-drum per cable, elastic tendons; tests/test_mujoco_mjcf.py builds it): the sim runs
    that model, state for state the offline plant loaded from the same mapping, the state's
    tensions the real ones (not the command)."""
    robot_file = tmp_path / "full.yaml"
    robot_file.write_text(yaml.safe_dump(FULL))
    robot = load_robot(robot_file)
    mapping = mapping_for(tmp_path, authors_spec(robot), tension_per_ctrl=-1.0)
    start = np.array([0.1, 0.05, 1.0])
    tensions = static_tensions(robot, start)
    steps = 5
    odom_at, state_at = held_in_lockstep(
        graph, client, {"robot": str(robot_file), "mujoco_model": str(mapping),
                        "initial_position": start.tolist()}, tensions, steps)
    plant = make_plant(robot, 1, "mujoco", mjcf=mapping)
    assert isinstance(plant, MujocoPlant)
    plant.reset(start[None])
    for k in range(1, steps + 1):
        plant.step(tensions[None], 0.1)
        state = state_at[k * STEP_NS]
        np.testing.assert_allclose(xyz(state.position), plant.position[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(pose_of(odom_at[k * STEP_NS])[1], plant.orientation[0],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.tensions, plant.cable_tensions[0], atol=1e-12)
    assert not np.allclose(state.tensions, tensions, atol=1e-3)  # the real ones, elastic
    assert "MuJoCo physics (" + str(mapping) + ")" in graph.nodes[0].log()


@pytest.mark.parametrize("params, message", [
    ({"mujoco_model": "mine.yaml"},
     "mujoco_model 'mine.yaml' is for plant:=mujoco, not plant:=point"),
    ({"plant": "mujoco", "mujoco_model": "/nowhere/mine.yaml"},
     "MuJoCo mapping not found: /nowhere/mine.yaml"),
])
def test_a_bad_mujoco_model_is_one_line_at_start(graph, params, message):
    proc = node(graph, "sim_node", params={"marker_rate": 0.0, **params})
    deadline = time.monotonic() + 30
    while proc.running and time.monotonic() < deadline:
        time.sleep(0.1)
    log = proc.log()
    assert proc.proc is not None and proc.proc.returncode not in (None, 0), log[-2000:]
    assert message in log and "Traceback" not in log, log[-2000:]
    graph.nodes.remove(proc)


pytestmark = pytest.mark.ros


def test_the_tilt_limit_holds_the_box_before_it_turns_and_says_so(graph, client, tmp_path):
    """Held by the point-mass static tensions at (0.5, 0, 1), the box tied at its corners
    swings past 25 degrees within a second (about its rest of 17); with tilt_limit 15 degrees
    sim_node brakes first: the tilt over DDS never passes the limit by more than the guard's
    bound (cdpr_ros.safety.tilt), the hold is one fault in /diagnostics, counted once, and
    the box stays where it was braked while commands keep coming (refused: it holds)."""
    robot_file = tmp_path / "box.yaml"
    robot_file.write_text(yaml.safe_dump(load_robot().to_dict() | {"end_effector": BOX}))
    robot = load_robot(robot_file)
    start = np.array([0.5, 0.0, 1.0])
    limit = math.radians(15.0)
    tensions = static_tensions(robot, start)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    odom = client.collect(Odometry, "cdpr/odometry", DEEP)
    node(graph, "sim_node", params={
        "plant": "mujoco", "lockstep": True, "control_period": 0.1, "lockstep_timeout": 0.3,
        "marker_rate": 0.0, "robot": str(robot_file), "initial_position": start.tolist(),
        "tilt_limit": limit})
    pub = client.publisher(CableForces, "cdpr/cable_forces", COMMAND_QOS)
    wait_until(lambda: pub.get_subscription_count() > 0 and len(odom) > 0, 30, "sim", graph)
    time.sleep(1.0)  # our writer sees the match before the sim's reader does: give it time
    for k in range(10):
        msg = CableForces(tensions=tensions.tolist(), controller="probe")
        msg.header.stamp = ns_to_stamp(k * STEP_NS, Time)
        pub.publish(msg)
        wait_until(lambda k=k: sim_counts(diags).get("tilt_holds") == "1" or any(
            stamp_to_ns(m.header.stamp) == (k + 1) * STEP_NS for _, m in list(odom)),
            10, f"step {k + 1} or a hold", graph)
        if sim_counts(diags).get("tilt_holds") == "1":
            break
    assert sim_counts(diags).get("tilt_holds") == "1", sim_counts(diags)
    time.sleep(1.0)  # held: the lockstep times out and steps, braked, every 0.3 s
    poses = [pose_of(m) for _, m in sorted(list(odom),
                                           key=lambda s: stamp_to_ns(s[1].header.stamp))]
    tilts = [float(tilt_of(q)) for _, q in poses]
    print(f"tilt over DDS with a 15 deg limit (deg): {np.round(np.degrees(tilts), 2).tolist()}")
    margin = overshoot_bound(angular_acceleration_bound(robot), TILT_CHECK_PERIOD)
    assert max(tilts) <= limit + margin
    assert len(poses) >= 3 and all(np.array_equal(p, poses[-1][0]) and
                                   np.array_equal(q, poses[-1][1]) for p, q in poses[-3:])
    messages = [s.message for _, m in list(diags) for s in m.status if s.name == "cdpr/sim_node"]
    assert any("tilt" in text for text in messages), messages[-3:]
    assert sim_counts(diags).get("tilt_holds") == "1"
    # the control: the same tensions without the limit swing the same box past 25 degrees
    # within the second (offline: the lockstep graph is the offline run)
    free = MujocoPlant(robot, 1)
    free.reset(start[None])
    swing = []
    for _ in range(10):
        free.step(tensions[None], 0.1)
        swing.append(float(free.tilt[0]))
    assert max(swing) > math.radians(25.0)
