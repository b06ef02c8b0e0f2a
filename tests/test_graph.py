"""The node graph: real processes of the installed executables over real DDS (isolated domain).

Each test starts the nodes it needs, observes them through a GraphClient and stops them.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.robot import load_robot
from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.paths import config_dir, policies_dir
from cdpr_ros.reference.trajectories import TimedTrajectory, make_timed
from cdpr_ros.ros.conversions import stamp_to_ns, xyz

pytestmark = pytest.mark.ros
ROBOT = load_robot()
CIRCLE_START = [0.5, 0.0, 1.0]
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)  # the test drops nothing


def node(graph, name, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))


def sim_counts(diags: list) -> dict[str, str]:
    for _, msg in reversed(diags):
        for status in msg.status:
            if status.name == "cdpr/sim_node":
                return {kv.key: kv.value for kv in status.values}
    return {}


def test_every_node_starts_from_its_params_file(graph, client):
    """Each executable starts with --params-file and -p and serves its parameters."""
    cfg = config_dir()
    node(graph, "sim_node", params_file=cfg / "sim_node.yaml", params={"state_rate": 20.0})
    node(graph, "pid_controller", params_file=cfg / "pid_controller.yaml")
    node(graph, "policy_controller", params_file=cfg / "policy_controller.yaml")
    node(graph, "trajectory_publisher", params_file=cfg / "trajectory_publisher.yaml")
    node(graph, "command_arbiter", params_file=cfg / "command_arbiter.yaml")
    expect = {"sim_node": ("state_rate", 20.0), "pid_controller": ("control_rate", 10.0),
              "policy_controller": ("policy", "trpo"),
              "trajectory_publisher": ("trajectory", "circle"),
              "command_arbiter": ("active_controller", "pid")}
    for name, (param, value) in expect.items():
        assert client.get_parameters(name, [param], timeout=30.0) == [value]
    graph.check_running()


def pid_graph(graph, rate=10.0, lockstep=False, extra_sim=None):
    sim = {"initial_position": CIRCLE_START, "lockstep": lockstep, "control_period": 1 / rate,
           "expected_command_period": 1 / rate, "marker_rate": 0.0, **(extra_sim or {})}
    node(graph, "sim_node", params=sim)
    ctrl = {"control_rate": rate}
    traj = {"trajectory": "circle", "mode": "timed", "running": False}
    if lockstep:
        ctrl.update(trigger="state", use_sim_time=True)
        traj.update(sync_to_state=True, use_sim_time=True)
    node(graph, "pid_controller", params=ctrl)
    node(graph, "trajectory_publisher", params=traj)


def test_lockstep_graph_reproduces_offline_evaluation(graph, client):
    """Lockstep: every state of the graph run equals the offline run to 1e-9 m."""
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    pid_graph(graph, lockstep=True)
    wait_until(lambda: len(states) > 0, 30, "first state", graph)
    ok = client.set_parameters("trajectory_publisher", {"running": True})
    assert ok == [(True, "")]
    traj = make_timed("circle")
    offline = run_timed(PIDController(ROBOT, load_gains(None, 0.1)), ROBOT, traj, dt=0.1)
    n = len(offline.times)
    t_start = time.monotonic()
    wait_until(lambda: max((stamp_to_ns(m.header.stamp) for _, m in states), default=0)
               >= (n - 1) * 10**8 + 10**8 * 2, 60, "13 s of lockstep", graph)
    wall = time.monotonic() - t_start
    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in states}
    got = np.array([by_stamp[k * 10**8] for k in range(n)])  # sim time starts at 0
    np.testing.assert_allclose(got, offline.positions, rtol=0, atol=1e-9)
    assert wall < 13.0  # faster than real time


def timed_rms(states, commands, setpoints, traj, duration):
    """RMS of |p - p_ref| at the control instants (the stamps of the commands sent)."""
    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in states}
    t0 = stamp_to_ns(setpoints[0][1].header.stamp)
    errors = []
    window = [c for _, c in commands
              if t0 <= stamp_to_ns(c.header.stamp) <= t0 + duration * 1e9]
    assert len(window) >= 0.95 * duration * 10  # the controller kept its rate
    for cmd in window:
        stamp = stamp_to_ns(cmd.header.stamp)
        if stamp in by_stamp:
            ref = traj.sample((stamp - t0) * 1e-9).position
            errors.append(np.linalg.norm(by_stamp[stamp] - ref))
    # a loaded test machine may drop some states on the test's own subscriber
    assert len(errors) > 0.8 * len(window)
    return float(np.sqrt(np.mean(np.square(errors))))


REAL_TIME_LATENCY_S = 0.01
"""What real time adds to the offline run: each command takes effect up to one state period
(100 Hz) after the state it was computed from (the state the timer-driven controller reads is
that old at most; delivery and compute add ~1 ms). Measured: 0.554, 0.567, 0.595 mm over 3 runs
at load average 9-10 on 2 cores, against 0.491 mm offline: like the offline run with commands
U(0, 3-5 ms) late (0.56-0.67 mm at 5 ms). Bound: the offline run with commands U(0, 10 ms)
late (seed 0: 0.99 mm), where the old max(10 %, 1 mm) allowed 1.49 mm; below, 10 % under the
offline RMS (the test's subscriber may miss up to 20 % of the instants it scores)."""


def live_pid_circle(graph, client, extra_sim: dict | None = None
                    ) -> tuple[float, TimedTrajectory, float]:
    """sim_node (+ ``extra_sim``) + pid_controller + trajectory_publisher in real time: the
    circle once, scored as the offline run is (:func:`timed_rms`): (live RMS, the trajectory,
    the scored duration). A starved sim (a heavily loaded machine) shows as gaps: said so
    rather than just failing a bound."""
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    pid_graph(graph, extra_sim=extra_sim)
    wait_until(lambda: len(commands) > 5, 30, "first commands", graph)
    # gaps while the other processes still start up are not the run's: count from here on
    wait_until(lambda: sim_counts(diags), 10, "the sim's diagnostics", graph)
    time.sleep(1.1)  # one more diagnostics period (1 Hz; a gap is also reported at once)
    gaps_before = sim_counts(diags)["gaps"]
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    traj = make_timed("circle")
    duration = traj.duration + 2.0
    wait_until(lambda: len(setpoints) > 0, 10, "setpoints", graph)
    time.sleep(duration + 0.5)
    graph.check_running()
    assert sim_counts(diags).get("gaps") == gaps_before, (
        f"the sim counted gaps during the run: {sim_counts(diags)}, {gaps_before} before it")
    return timed_rms(states, commands, setpoints, traj, duration), traj, duration


def test_real_time_graph_matches_offline_evaluation(graph, client):
    live, traj, _ = live_pid_circle(graph, client)
    offline = run_timed(PIDController(ROBOT, load_gains(None, 0.1)), ROBOT, traj, dt=0.1)
    late = run_timed(PIDController(ROBOT, load_gains(None, 0.1)), ROBOT, traj, dt=0.1,
                     max_latency=REAL_TIME_LATENCY_S)
    print(f"real-time RMS {live * 1e3:.3f} mm, offline {offline.rms * 1e3:.3f} mm, "
          f"{REAL_TIME_LATENCY_S * 1e3:g} ms late {late.rms * 1e3:.3f} mm")
    assert 0.9 * offline.rms <= live <= late.rms, (live, offline.rms, late.rms)


def test_control_rate_changes_at_runtime(graph, client):
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    pid_graph(graph, rate=10.0)
    wait_until(lambda: len(commands) > 3, 30, "first commands", graph)

    def rate_over(seconds: float) -> float:
        start = len(commands)
        time.sleep(seconds)
        times = [t for t, _ in commands[start:]]
        return (len(times) - 1) / (times[-1] - times[0])

    assert rate_over(2.0) == pytest.approx(10.0, rel=0.1)
    assert client.set_parameters("pid_controller", {"control_rate": 25.0}) == [(True, "")]
    time.sleep(0.3)
    assert rate_over(2.0) == pytest.approx(25.0, rel=0.1)
    ok, reason = client.set_parameters("pid_controller", {"control_rate": 5000.0})[0]
    assert not ok and "range" in reason.lower()


def test_malformed_commands_never_reach_the_plant(graph, client):
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    node(graph, "sim_node", params={"initial_position": CIRCLE_START, "marker_rate": 0.0})
    pub = client.publisher(CableForces, "cdpr/cable_forces", DEEP)
    wait_until(lambda: pub.get_subscription_count() > 0 and len(states) > 0, 30, "sim", graph)
    bad = [[float("nan"), 1.0, 1.0, 1.0], [1.0, float("inf"), 1.0, 1.0], [1.0, 2.0, 3.0],
           [1.0] * 5, []]
    # fresh stamps (a stale one is rejected, #11); the last is clipped: it is within sim_node's
    # clip_tolerance of 0.01 N (further out is rejected, #11)
    for tensions in [*bad, [15.005, -0.005, 5.0, 5.0]]:
        msg = CableForces(tensions=tensions, controller="fuzz")
        msg.header.stamp = client.node.get_clock().now().to_msg()
        pub.publish(msg)
    wait_until(lambda: sim_counts(diags).get("rejected") == "5", 10, "5 rejections", graph)
    assert sim_counts(diags)["clipped"] == "1"
    # bytes that are no CableForces (the robot reads the raw bytes): each rejected and counted
    good = serialize_message(msg)
    for garbage in (good[:9], b"\x00\x07\x00\x00" + good[4:], good + b"\x01" * 8):
        pub.publish(garbage)
    wait_until(lambda: sim_counts(diags).get("rejected_malformed") == "3", 10,
               "3 malformed commands", graph)
    assert sim_counts(diags)["rejected"] == "8"
    count = len(states)
    time.sleep(0.3)
    assert len(states) > count  # still running
    applied = np.array([list(m.tensions) for _, m in states])
    assert np.all(np.isfinite(applied)) and applied.shape[1] == 4
    assert np.all((applied >= 0) & (applied <= 15))
    assert any(np.allclose(row, [15.0, 0.0, 5.0, 5.0]) for row in applied)


def test_runtime_controller_swap(graph, client):
    """pid -> trpo -> trpo_b (policy <-> policy) -> pid through command_arbiter's parameter:
    measured at the sim, no period without a command and nothing from the old controller
    after a switch; invalid values are rejected and change nothing."""
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    node(graph, "sim_node", params={"initial_position": CIRCLE_START, "marker_rate": 0.0,
                                    "expected_command_period": 0.1})
    node(graph, "trajectory_publisher", params={"trajectory": "hold", "goal": CIRCLE_START})
    node(graph, "pid_controller", params={"output_topic": "cdpr/pid/cable_forces"})
    trpo_file = str(policies_dir() / "trpo.policy.json")  # by path: the exported file
    for name in ("trpo", "trpo_b"):
        node(graph, "policy_controller", node_name=name,
             params={"output_topic": f"cdpr/{name}/cable_forces", "controller_name": name,
                     "policy": trpo_file})
    node(graph, "command_arbiter", params={"controllers": ["pid", "trpo", "trpo_b"],
                                           "active_controller": "pid"})
    own = {name: client.collect(CableForces, f"cdpr/{name}/cable_forces", DEEP)
           for name in ("pid", "trpo", "trpo_b")}
    wait_until(lambda: len(commands) > 10 and all(len(m) > 10 for m in own.values()), 60,
               "every controller publishing", graph)
    # The switches are scored from here: three processes importing torch beside the running
    # PID on two cores can stall it at start-up, which is no part of a switch.
    time.sleep(1.1)  # a /diagnostics at 1 Hz (and one at once on each gap) has the count
    gaps_before = sim_counts(diags)["gaps"]
    for target in ("trpo", "trpo_b", "pid"):
        deadline = time.monotonic() + 20
        while True:  # wait until the incoming controller publishes
            result = client.set_parameters("command_arbiter", {"active_controller": target})
            if result[0][0] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert result == [(True, "")], result
        time.sleep(1.5)
        ok, reason = client.set_parameters("command_arbiter", {"active_controller": "nope"})[0]
        assert not ok and "unknown controller" in reason
    assert client.get_parameters("command_arbiter", ["active_controller"]) == ["pid"]
    ok, reason = client.set_parameters("trpo", {"policy": "no_such_policy"})[0]
    assert not ok and "no policy named" in reason
    time.sleep(1.2)
    graph.check_running()
    forwarded = [(stamp_to_ns(m.header.stamp), m.controller) for _, m in commands]
    switches = [(a[1], b[1], (b[0] - a[0]) * 1e-9)
                for a, b in zip(forwarded, forwarded[1:], strict=False) if a[1] != b[1]]
    assert [(a, b) for a, b, _ in switches] == [("pid", "trpo"), ("trpo", "trpo_b"),
                                                ("trpo_b", "pid")]
    # no period without a command at a switch: the last command of the old controller and
    # the first of the new one are one control period apart (at most 1.5, the sim's gap rule)
    assert all(dt <= 1.5 * 0.1 for _, _, dt in switches), switches
    # gaps counted by the sim over the whole run: at most one, which a starved process on a
    # 2-core CI machine caused once away from any switch (the switches are checked above)
    assert int(sim_counts(diags)["gaps"]) <= int(gaps_before) + 1, sim_counts(diags)


def test_lockstep_waypoint_mode_reproduces_the_paper_protocol(graph, client):
    """Waypoint mode in lockstep follows run_waypoints step for step (paper's protocol)."""
    from cdpr_ros.evaluation.protocols import run_waypoints
    from cdpr_ros.reference.trajectories import waypoints

    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    node(graph, "sim_node", params={"initial_position": CIRCLE_START, "lockstep": True,
                                    "control_period": 0.1, "marker_rate": 0.0})
    node(graph, "pid_controller", params={"trigger": "state", "use_sim_time": True})
    node(graph, "trajectory_publisher", params={
        "trajectory": "circle", "mode": "waypoint", "running": False, "sync_to_state": True,
        "use_sim_time": True})
    wait_until(lambda: len(states) > 0, 30, "first state", graph)
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    pts = waypoints("circle")
    offline = run_waypoints(PIDController(ROBOT, load_gains(None, 0.1)), ROBOT, pts)
    n = offline.steps
    wait_until(lambda: any(m.final for _, m in setpoints) and max(
        stamp_to_ns(m.header.stamp) for _, m in states) >= n * 10**8, 60, "the last waypoint",
        graph)
    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in states}
    got = np.array([by_stamp[k * 10**8] for k in range(n + 1)])
    np.testing.assert_allclose(got, offline.positions, rtol=0, atol=1e-9)
    # the waypoint index advanced exactly where the offline protocol moved on
    index_at = {stamp_to_ns(m.header.stamp): m.index for _, m in setpoints}
    switches = [k for k in range(1, n) if index_at.get(k * 10**8) != index_at.get((k - 1) * 10**8)]
    assert len(switches) == len(pts) - 2


def test_trajectory_publisher_start_stop_restart_services(graph, client):
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    node(graph, "trajectory_publisher", params={"running": False})
    ok, message = client.trigger("trajectory_publisher/restart", timeout=30)
    assert ok and "running" in message
    assert client.get_parameters("trajectory_publisher", ["running"]) == [True]
    wait_until(lambda: len(setpoints) > 5, 10, "setpoints", graph)
    first = setpoints[0][1].segment
    assert client.trigger("trajectory_publisher/stop") == (True, "circle (timed) stopped")
    time.sleep(0.3)
    count = len(setpoints)
    time.sleep(0.5)
    assert len(setpoints) == count  # stopped: nothing published
    assert client.trigger("trajectory_publisher/start")[0]
    wait_until(lambda: len(setpoints) > count, 10, "setpoints again", graph)
    assert setpoints[-1][1].segment > first and setpoints[-1][1].index < 10  # from the start
    ok, reason = client.set_parameters("trajectory_publisher", {"trajectory": "zigzag"})[0]
    assert not ok and "unknown trajectory" in reason


def test_the_client_destroys_a_publisher_between_two_spins(client):
    """GraphClient.destroy_publisher runs on the spin thread; the thread spins on after it
    (destroyed from another thread mid-wait, rclpy raised InvalidHandle there and ended it)."""
    topic = "/cdpr/test_destroyed_publisher"
    publishers = [client.publisher(CableForces, topic, QoSProfile(depth=1)) for _ in range(20)]
    assert client.node.count_publishers(topic) == 20
    for publisher in publishers:
        client.destroy_publisher(publisher)
    assert client.node.count_publishers(topic) == 0
    assert client.thread.is_alive()
    diags = client.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=10))
    assert diags == [] and client.thread.is_alive()
