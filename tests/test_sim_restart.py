"""kill -9 of sim_node with real processes: the controllers stay alive and idle, a new sim is
picked up.

Graph: sim_node, trajectory_publisher (circle), pid_controller (active) and a
policy_controller (``ppo_track``, hot standby), both behind a command_arbiter. While no state
arrives, no controller publishes (each command is computed from a new state) and nothing
reaches ``cdpr/cable_forces``; the processes keep running. A new sim_node is picked up without
restarting anything else: commands resume on every topic and the end effector tracks the circle
again, within a stated bound.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from _figures import record
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cdpr_ros.nodes.command_arbiter import DIAGNOSTIC_NAME
from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.reference.setpoints import StampedSetpoint
from cdpr_ros.ros.conversions import stamp_to_ns, xyz

pytestmark = pytest.mark.ros
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
START = [0.5, 0.0, 1.0]  # where the default circle starts
PERIOD = 0.1  # the controllers' 10 Hz
CONTROLLERS = ("pid", "ppo_track")
IN_FLIGHT_S = 0.3  # after the kill: a command computed from the last state may still arrive
OUTAGE_S = 3.0
BOUND_M = 0.01  # tracking error after the restart: max distance over a 1 s window
# PID on this circle (20 s period) tracks within about 1 mm; 10 mm leaves room for a loaded
# 2-core machine (late states, late commands) and is still far below the 0.19 m swing.
RECOVER_S = 20.0  # the new sim's first states to tracking again (observed: 2 to 5 s)


def node(graph, name: str, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))


def start_sim(graph) -> NodeProcess:
    return node(graph, "sim_node", params={"initial_position": START, "marker_rate": 0.0,
                                           "expected_command_period": PERIOD})


def tracking_error(states: list, setpoints: list, t0: float, t1: float) -> float:
    """Largest distance of the end effector from the reference at its stamp (the newest
    setpoint before it, carried by its velocity and acceleration) over states received in
    [t0, t1] (monotonic s)."""
    sps = sorted((stamp_to_ns(m.header.stamp), m) for _, m in list(setpoints))
    stamps = np.array([s for s, _ in sps])
    errors = []
    for t, m in list(states):
        if t0 <= t <= t1:
            stamp = stamp_to_ns(m.header.stamp)
            i = int(np.searchsorted(stamps, stamp, side="right")) - 1
            if i >= 0:
                sp = sps[i][1]
                ref = StampedSetpoint(sps[i][0], xyz(sp.position), xyz(sp.velocity),
                                      xyz(sp.acceleration), bool(sp.final)).at(stamp)
                errors.append(float(np.linalg.norm(xyz(m.position) - ref.position)))
    if not errors:
        return float("inf")
    return max(errors)


def arbiter_levels(diags: list, after: float) -> list[tuple[int, str]]:
    return [(s.level[0], s.message) for t, msg in list(diags) if t > after for s in msg.status
            if s.name == DIAGNOSTIC_NAME]


def test_controllers_stay_alive_and_idle_without_a_sim_and_pick_up_a_new_one(graph, client):
    forwarded = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    own = {n: client.collect(CableForces, f"cdpr/{n}/cable_forces", DEEP) for n in CONTROLLERS}
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    sim = start_sim(graph)
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "period": 20.0,
                                                "running": False})
    controllers = [
        node(graph, "pid_controller", params={"output_topic": "cdpr/pid/cable_forces"}),
        node(graph, "policy_controller", params={
            "policy": "ppo_track", "controller_name": "ppo_track",
            "output_topic": "cdpr/ppo_track/cable_forces"})]
    arbiter = node(graph, "command_arbiter", params={"controllers": list(CONTROLLERS),
                                                     "active_controller": "pid"})
    controllers.append(arbiter)
    wait_until(lambda: sum(m.controller == "pid" for _, m in list(forwarded)) > 20, 60,
               "pid's commands forwarded to the sim", graph)
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    time.sleep(2.5)  # past the circle's smooth start
    wait_until(lambda: tracking_error(states, setpoints, time.monotonic() - 1.0,
                                      time.monotonic()) < BOUND_M,
               RECOVER_S, f"tracking the circle within {BOUND_M} m", graph, poll=0.2)
    now = time.monotonic()
    before = tracking_error(states, setpoints, now - 1.0, now)

    # --- kill -9 the sim: every controller stays up and publishes nothing
    assert sim.proc is not None
    sim.proc.kill()
    sim.proc.wait()
    graph.nodes.remove(sim)
    killed = time.monotonic()
    time.sleep(OUTAGE_S)
    graph.check_running()  # the controllers and the arbiter are still running
    quiet = killed + IN_FLIGHT_S
    late = {topic: sum(t > quiet for t, _ in list(msgs)) for topic, msgs in
            [("cdpr/cable_forces", forwarded)] + [(f"cdpr/{n}/cable_forces", own[n])
                                                  for n in CONTROLLERS]}
    print(f"commands after the kill (+{IN_FLIGHT_S} s), per topic: {late}")
    assert late == dict.fromkeys(late, 0), late
    record("commands_during_outage", sum(late.values()), "commands", "0 on each topic")
    assert not [t for t, _ in list(states) if t > quiet]  # no other sim was publishing
    errors = [m for level, m in arbiter_levels(diags, killed) if level == DiagnosticStatus.ERROR[0]]
    assert errors and errors[-1].startswith("nothing forwarded: 'pid' silent for"), errors

    # --- a new sim_node: picked up, commands resume everywhere, tracking again
    start_sim(graph)
    restarted = time.monotonic()
    for topic, msgs in [("cdpr/cable_forces", forwarded)] + [
            (f"cdpr/{n}/cable_forces", own[n]) for n in CONTROLLERS]:
        wait_until(lambda msgs=msgs: sum(t > restarted for t, _ in list(msgs)) > 5, 60,
                   f"commands on {topic} after the restart", graph)
    wait_until(lambda: any(t > restarted for t, _ in list(states)), 30,
               "the new sim's states here too", graph)  # this reader may match later
    first_state = min(t for t, _ in list(states) if t > restarted)
    wait_until(lambda: tracking_error(states, setpoints, time.monotonic() - 1.0,
                                      time.monotonic()) < BOUND_M,
               RECOVER_S, f"tracking within {BOUND_M} m again", graph, poll=0.2)
    recovered = time.monotonic()
    time.sleep(2.0)
    after = tracking_error(states, setpoints, recovered, time.monotonic())
    print(f"tracking error max before the kill {before * 1e3:.2f} mm, after the restart "
          f"{after * 1e3:.2f} mm; first state {first_state - restarted:.1f} s after the "
          f"start, tracking within {BOUND_M * 1e3:.0f} mm {recovered - first_state:.1f} s "
          "after it")
    assert after < BOUND_M, after
    for name, value, unit in [("error_max_before_kill", before * 1e3, "mm"),
                              ("error_max_after_restart", after * 1e3, "mm"),
                              ("tracking_after_first_state", recovered - first_state, "s")]:
        record(name, value, unit)
    assert {m.controller for t, m in list(forwarded) if t > restarted} == {"pid"}
    assert client.get_parameters("command_arbiter", ["active_controller"]) == ["pid"]
    wait_until(lambda: any(level == DiagnosticStatus.OK[0]
                           for level, _ in arbiter_levels(diags, recovered)),
               3.0, "the arbiter OK again", graph)
    assert all(p.running for p in controllers)
