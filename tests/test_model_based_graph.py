"""A runtime swap PID -> model-based -> policy behind command_arbiter, real processes.

sim_node, trajectory_publisher, pid_controller, model_based_controller and policy_controller
(ppo_residual, the residual policy on the model-based controller) all run (hot standby); one
slow circle is driven by each in turn, switched through the arbiter's ``active_controller``
parameter. After each switch the robot is driven by that
controller (the ``controller`` field of what reaches ``cdpr/cable_forces``) and tracks the
circle within that controller's bound.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.ros.conversions import stamp_to_ns, xyz

pytestmark = pytest.mark.ros
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
POLICY = "ppo_residual"
PERIOD = 18.0  # s: one circle, 6 s per controller
SWITCHES = (("pid", 0.0), ("model_based", 6.0), (POLICY, 12.0))  # who, from (s after the start)
SETTLE = 1.0  # s after a switch before the window is scored
MARGIN = 0.3  # s before the next switch where it ends
# RMS bounds (m) in real time at 10 Hz on a loaded 2-core machine. Offline (timed protocol,
# this circle): PID 0.32 mm, model-based 0.013 mm, ppo_residual 0.43 mm (1.3 mm with commands
# up to 20 ms late); live, measured: PID 0.4 mm, model-based 0.03 mm (ppo_track, the policy
# this test swapped to before: 1.9 offline, 2.0 mm live, bound 6 mm). A starved sim (a period
# without a command, counted as a gap) once took the PID's window to 2.5 mm; the bounds leave
# room for that.
BOUNDS = {"pid": 0.003, "model_based": 0.001, POLICY: 0.004}

def sim_gaps(diags: list) -> str:
    """The sim's gap counter, first and last report (a loaded machine shows here)."""
    counts = [kv.value for _, msg in list(diags) for st in msg.status
              if st.name == "cdpr/sim_node" for kv in st.values if kv.key == "gaps"]
    return f"{counts[0]} -> {counts[-1]}" if counts else "no report"


def start(graph, name: str, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))


def test_swap_pid_to_model_based_to_policy_at_runtime(graph, client):
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    start(graph, "sim_node", params={"initial_position": [0.5, 0.0, 1.0], "marker_rate": 0.0,
                                     "expected_command_period": 0.1})
    start(graph, "trajectory_publisher", params={"trajectory": "circle", "period": PERIOD,
                                                 "running": False})
    start(graph, "pid_controller", params={"output_topic": "cdpr/pid/cable_forces"})
    start(graph, "model_based_controller",
          params={"output_topic": "cdpr/model_based/cable_forces"})
    start(graph, "policy_controller", node_name=POLICY,
          params={"policy": POLICY, "controller_name": POLICY,
                  "output_topic": f"cdpr/{POLICY}/cable_forces"})
    start(graph, "command_arbiter", params={"controllers": [name for name, _ in SWITCHES],
                                            "active_controller": "pid"})
    own = {name: client.collect(CableForces, f"cdpr/{name}/cable_forces", DEEP)
           for name, _ in SWITCHES}
    wait_until(lambda: all(len(m) > 5 for m in own.values()), 60, "every controller", graph)
    wait_until(lambda: sum(m.controller == "pid" for _, m in list(commands)) > 5, 30,
               "pid's commands forwarded", graph)
    wait_until(lambda: client.node.count_subscribers("/cdpr/setpoint") >= 4, 30,
               "the controllers subscribed to cdpr/setpoint", graph)

    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    wait_until(lambda: any(m.index == 0 for _, m in list(setpoints)), 10, "the circle", graph)
    t0 = next(stamp_to_ns(m.header.stamp) for _, m in list(setpoints) if m.index == 0)
    began = t0 * 1e-9  # the stamps are the system clock's (no sim time here)
    for name, at in SWITCHES[1:]:
        time.sleep(max(0.0, began + at - time.time()))
        assert client.set_parameters("command_arbiter", {"active_controller": name}) == \
            [(True, "")]
    circle = make_timed("circle", period=PERIOD)
    time.sleep(max(0.0, began + circle.duration + 1.0 - time.time()))
    graph.check_running()

    by_stamp = {stamp_to_ns(m.header.stamp): xyz(m.position) for _, m in list(states)}
    forwarded = [(stamp_to_ns(m.header.stamp), m.controller) for _, m in list(commands)]
    # each window ends MARGIN before the next switch: a command computed from a state
    # sampled just before a switch is forwarded just after it
    ends = [at - MARGIN for _, at in SWITCHES[1:]] + [circle.duration]
    for (name, at), end in zip(SWITCHES, ends, strict=True):
        lo, hi = t0 + int((at + SETTLE) * 1e9), t0 + int(end * 1e9)
        window = [(stamp, who) for stamp, who in forwarded if lo <= stamp <= hi]
        assert len(window) >= 0.9 * (end - at - SETTLE) * 10, (name, len(window))
        assert {who for _, who in window} == {name}, (name, {who for _, who in window})
        errors = [np.linalg.norm(by_stamp[s] - circle.sample((s - t0) * 1e-9).position)
                  for s, _ in window if s in by_stamp]
        assert len(errors) > 0.8 * len(window)
        rms = float(np.sqrt(np.mean(np.square(errors))))
        print(f"{name:>12}: RMS {rms * 1e3:.3f} mm, max {max(errors) * 1e3:.3f} mm over "
              f"{len(errors)} control instants after its switch (bound {BOUNDS[name] * 1e3} mm)")
        assert rms <= BOUNDS[name], (name, rms, f"sim gaps over the run: {sim_gaps(diags)}")
