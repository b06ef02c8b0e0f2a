"""Composed mode: ``compose`` runs several nodes in one process on one executor, over real DDS
to the outside (a GraphClient in its own context), each node with its own parameters."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from cdpr_msgs.msg import CableForces, EndEffectorState

from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.robot import load_robot
from cdpr_ros.nodes.compose import COMPOSABLE, node_names
from cdpr_ros.orchestration.graph import composed, executable, wait_until
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.ros.conversions import stamp_to_ns, xyz
from tests.test_graph import DEEP

ROBOT = load_robot()
START = [0.5, 0.0, 1.0]


def test_lockstep_composed_graph_reproduces_offline_evaluation(graph, client, tmp_path):
    """sim_node + pid_controller + trajectory_publisher in one process, lockstep: every state
    equals the offline run to 1e-9 m, as the three-process graph does (test_graph)."""
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    proc = graph.add(composed({
        "sim_node": {"initial_position": START, "lockstep": True, "control_period": 0.1,
                     "expected_command_period": 0.1, "marker_rate": 0.0},
        "pid_controller": {"control_rate": 10.0, "trigger": "state", "use_sim_time": True},
        "trajectory_publisher": {"trajectory": "circle", "mode": "timed", "running": False,
                                 "sync_to_state": True, "use_sim_time": True},
    }, tmp_path / "graph.yaml", env=graph.env, log_dir=graph.log_dir))
    wait_until(lambda: len(states) > 0, 30, "first state", graph)
    # each node has its own parameters, from its own section
    assert client.get_parameters("sim_node", ["lockstep"], timeout=30.0) == [True]
    assert client.get_parameters("pid_controller", ["trigger"]) == ["state"]
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    traj = make_timed("circle")
    offline = run_timed(PIDController(ROBOT, load_gains(None, 0.1)), ROBOT, traj, dt=0.1)
    n = len(offline.times)
    wait_until(lambda: max((stamp_to_ns(m.header.stamp) for _, m in states), default=0)
               >= (n + 1) * 10**8, 60, "13 s of lockstep", graph)
    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in states}
    got = np.array([by_stamp[k * 10**8] for k in range(n)])
    np.testing.assert_allclose(got, offline.positions, rtol=0, atol=1e-9)
    assert {c.controller for _, c in commands} == {"pid"}
    assert proc.stop(10.0) == 0, proc.log()[-3000:]


def test_compose_refuses_bad_node_lists(ros_env):
    exe = str(executable("compose"))
    cases = {(): "name the nodes to compose",
             ("sim_node", "servo_drivr"): "cannot compose 'servo_drivr'",
             ("pid_controller", "pid_controller"): "'pid_controller' named twice",
             ("sim_node", "--ros-args", "-r", "__node:=x"): "__node remap"}
    for args, message in cases.items():
        out = subprocess.run([exe, *args], env=ros_env, capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 2, (args, out.stderr)
        assert message in out.stderr and "Traceback" not in out.stderr, (args, out.stderr)


def test_compose_help_says_how_and_starts_nothing(ros_env):
    for args in (["--help"], ["-h"], ["sim_node", "--help"]):
        out = subprocess.run([str(executable("compose")), *args], env=ros_env,
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, (args, out.stderr)
        assert out.stdout.startswith("usage: compose <node>"), out.stdout
        assert f"composable nodes: {', '.join(COMPOSABLE)}" in out.stdout


def test_node_names_and_every_composable_node_exists():
    assert node_names(["compose", "sim_node", "pid_controller", "--ros-args", "-p", "a:=1"]) \
        == ["sim_node", "pid_controller"]
    from cdpr_ros.nodes.compose import factory

    for name in COMPOSABLE:
        assert isinstance(factory(name), type), name


def test_a_bad_parameter_names_its_node(graph, tmp_path):
    proc = graph.add(composed({"sim_node": {"marker_rate": 0.0},
                               "pid_controller": {"control_rate": -5.0}},
                              tmp_path / "bad.yaml", env=graph.env, log_dir=graph.log_dir))
    deadline = time.monotonic() + 60
    while proc.running and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.proc is not None and proc.proc.returncode == 1, proc.log()[-2000:]
    assert "[pid_controller] error:" in proc.log() and "control_rate" in proc.log()
    graph.nodes.remove(proc)


pytestmark = pytest.mark.ros
