"""command_arbiter failover with real processes: sim_node, two PID controllers, the arbiter.

kill -9 of the active controller -> its fallback takes over within one max_command_age (plus a
check period), the robot keeps tracking and ``active_controller`` reads the fallback; the
fallback killed too -> nothing is forwarded and the arbiter reports ERROR; a switch to a dead
controller is refused; a switch to one that died a moment ago is undone.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
from _figures import record
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from cdpr_ros.nodes.command_arbiter import DIAGNOSTIC_NAME, check_period
from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.ros.contract import SETPOINT_QOS
from cdpr_ros.ros.conversions import stamp_to_ns, xyz

pytestmark = pytest.mark.ros
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
START = [0.5, 0.0, 1.0]  # where the default circle starts
MAX_AGE = 0.5
# The arbiter's own scheduling on a loaded 2-core machine (its check timer late, the dead
# controller's last command still in flight at the kill), on top of the rule's own bound. The
# failover is timed by the arbiter's clock: the source timestamp of the first command it
# forwarded from the fallback, against the kill; how late this observer took it is printed,
# not asserted (a full CI run once took 1.06 s to hand this process a command that the arbiter
# had sent in time: issue #22).
SLACK = 0.35


def pid(graph, name: str) -> NodeProcess:
    node = NodeProcess("pid_controller", node_name=name, env=graph.env, log_dir=graph.log_dir,
                       params={"output_topic": f"cdpr/{name}/cable_forces",
                               "controller_name": name})
    return graph.add(node)


def kill(graph, node: NodeProcess) -> None:
    """kill -9, reaped, and no longer one of the graph's nodes that must be running."""
    assert node.proc is not None
    node.proc.kill()
    node.proc.wait()
    graph.nodes.remove(node)


class Received:
    """A live view of a ``collect_sent`` list as (receive time, msg), as ``collect`` gives."""

    def __init__(self, sent: list) -> None:
        self.sent = sent

    def __iter__(self):
        return iter([(t, m) for t, m, _ in list(self.sent)])

    def __len__(self) -> int:
        return len(self.sent)


def arbiter_status(diags: list, after: float = 0.0) -> list[tuple[float, DiagnosticStatus]]:
    return [(t, s) for t, msg in list(diags) if t >= after for s in msg.status
            if s.name == DIAGNOSTIC_NAME]


def first(items: list, predicate, what: str, timeout: float, graph) -> tuple[float, Any]:
    found: list = []

    def seen() -> bool:
        found[:] = [(t, m) for t, m in list(items) if predicate(t, m)][:1]
        return bool(found)

    wait_until(seen, timeout, what, graph)
    return found[0]


def tracking_error(states: list, setpoints: list, t0: float, t1: float) -> float:
    """Largest distance of the end effector from the newest setpoint stamped before each state
    received in [t0, t1]."""
    sps = sorted((stamp_to_ns(m.header.stamp), xyz(m.position)) for _, m in list(setpoints))
    stamps = np.array([s for s, _ in sps])
    errors = []
    for t, m in list(states):
        if t0 <= t <= t1:
            i = int(np.searchsorted(stamps, stamp_to_ns(m.header.stamp), side="right")) - 1
            if i >= 0:
                errors.append(float(np.linalg.norm(xyz(m.position) - sps[i][1])))
    assert errors, "no states in the window"
    return max(errors)


def test_failover_to_the_fallback_then_to_nothing(graph, client):
    sent = client.collect_sent(CableForces, "cdpr/cable_forces", DEEP)
    commands = Received(sent)
    diags_sent = client.collect_sent(DiagnosticArray, "/diagnostics", DEEP)
    diags = Received(diags_sent)
    active = client.collect(String, "cdpr/active_controller", SETPOINT_QOS)
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    graph.add(NodeProcess("sim_node", env=graph.env, log_dir=graph.log_dir,
                          params={"initial_position": START, "marker_rate": 0.0,
                                  "expected_command_period": 0.1}))
    graph.add(NodeProcess("trajectory_publisher", env=graph.env, log_dir=graph.log_dir,
                          params={"trajectory": "circle", "period": 20.0}))
    procs = {"pid": pid(graph, "pid"), "pid_b": pid(graph, "pid_b")}
    own = {n: client.collect(CableForces, f"cdpr/{n}/cable_forces", DEEP) for n in procs}
    wait_until(lambda: all(len(m) > 5 for m in own.values()), 40, "both PIDs publishing", graph)
    arb = graph.add(NodeProcess(
        "command_arbiter", env=graph.env, log_dir=graph.log_dir,
        params={"controllers": ["pid", "pid_b"], "active_controller": "pid",
                "fallback_controllers": ["pid_b"], "max_command_age": MAX_AGE}))
    wait_until(lambda: sum(m.controller == "pid" for _, m in list(commands)) > 20, 30,
               "pid's commands forwarded", graph)

    # 1. The probe: a switch a moment after the target died. Either refused, or
    #    accepted and undone when pid_b's next command does not come; pid drives throughout.
    client.wait_for_service(SetParameters, "command_arbiter/set_parameters")  # goes out at once
    t_death = time.monotonic()
    kill(graph, procs["pid_b"])
    ok, reason = client.set_parameters("command_arbiter", {"active_controller": "pid_b"})[0]
    t_probe = time.monotonic()
    assert t_probe - t_death < 0.1, t_probe - t_death  # a probe "a moment after it died"
    first(commands, lambda t, m: t > t_probe + 0.1 and m.controller == "pid",
          "pid driving again after the switch to a dead pid_b", 2 * MAX_AGE + SLACK, graph)
    assert client.get_parameters("command_arbiter", ["active_controller"]) == ["pid"]
    if ok:
        assert "not confirmed" in arb.log() and "back to 'pid'" in arb.log()
    else:
        assert "is it running?" in reason
    assert client.set_parameters("command_arbiter", {"active_controller": "pid"}) == \
        [(True, "")]  # acknowledged: OK again
    procs["pid_b"] = pid(graph, "pid_b")  # restarted
    wait_until(lambda: sum(t > time.monotonic() - 0.5 for t, _ in list(own["pid_b"])) > 3, 40,
               "the restarted pid_b publishing", graph)
    time.sleep(1.0)  # its observed period settles (intervals across the restart are dropped)

    # 2. kill -9 the active controller: pid_b takes over.
    error_before = tracking_error(states, setpoints, time.monotonic() - 2.0, time.monotonic())
    t_kill, t_kill_ns = time.monotonic(), time.time_ns()
    kill(graph, procs["pid"])
    t_fail, _ = first(commands, lambda t, m: t > t_kill and m.controller == "pid_b",
                      "pid_b's commands forwarded", 5.0, graph)
    sent_ns = next(ns for t, m, ns in list(sent) if t > t_kill and m.controller == "pid_b")
    delay = (sent_ns - t_kill_ns) * 1e-9
    print(f"failover to pid_b {delay:.3f} s after the kill by the arbiter's clock, taken here "
          f"{t_fail - t_kill:.3f} s after it (max_command_age {MAX_AGE} s)")
    assert delay <= MAX_AGE + check_period(MAX_AGE) + SLACK, delay
    record("failover_after_kill", delay, "s",
           f"<= {MAX_AGE + check_period(MAX_AGE) + SLACK:g}")
    assert client.get_parameters("command_arbiter", ["active_controller"]) == ["pid_b"]
    wait_until(lambda: list(active)[-1][1].data == "pid_b", 2.0, "cdpr/active_controller",
               graph)
    wait_until(lambda: any(s.level == DiagnosticStatus.WARN and "failed over to 'pid_b'" in
                           s.message for _, s in arbiter_status(diags, t_kill)),
               2.0, "a WARN from the arbiter naming the failover", graph)
    time.sleep(3.0)
    error_after = tracking_error(states, setpoints, t_fail + 1.0, time.monotonic())
    print(f"tracking error max {error_before * 1e3:.1f} mm before, {error_after * 1e3:.1f} mm "
          "after the failover")
    assert error_after < max(2 * error_before, error_before + 0.02), (error_before, error_after)
    record("error_max_before_failover", error_before * 1e3, "mm")
    record("error_max_after_failover", error_after * 1e3, "mm")
    assert "failover:" in arb.log()

    # 3. kill -9 the fallback too: nothing is forwarded, the arbiter says ERROR.
    t_kill2, t_kill2_ns = time.monotonic(), time.time_ns()
    kill(graph, procs["pid_b"])
    diags_now = lambda: arbiter_status(diags, t_kill2)  # noqa: E731
    wait_until(lambda: any(s.level == DiagnosticStatus.ERROR for _, s in diags_now()),
               5.0, "an ERROR from the arbiter", graph)
    t_err, error = next((t, s) for t, s in diags_now() if s.level == DiagnosticStatus.ERROR)
    err_ns = next(ns for t, msg, ns in list(diags_sent) if t == t_err and any(
        s is error for s in msg.status))
    print(f"arbiter ERROR {(err_ns - t_kill2_ns) * 1e-9:.3f} s after the fallback was killed "
          f"by its clock, taken here {t_err - t_kill2:.3f} s after: {error.message}")
    assert (err_ns - t_kill2_ns) * 1e-9 <= MAX_AGE + check_period(MAX_AGE) + SLACK
    assert error.message.startswith("nothing forwarded: 'pid_b' silent for") and \
        "no fresh fallback" in error.message
    record("error_after_fallback_killed", (err_ns - t_kill2_ns) * 1e-9, "s",
           f"<= {MAX_AGE + check_period(MAX_AGE) + SLACK:g}")
    record("error_message", error.message)
    wait_until(lambda: list(active)[-1][1].data == "", 2.0, "cdpr/active_controller ''", graph)
    time.sleep(1.0)
    assert not [m for t, m in list(commands) if t > t_err + 0.05]  # nothing forwarded
    assert client.get_parameters("command_arbiter", ["active_controller"]) == ["pid_b"]
    last = arbiter_status(diags)[-1][1]
    assert last.level == DiagnosticStatus.ERROR  # still: it says what is happening now

    # 4. A switch to a dead controller is refused, with the reason.
    ok, reason = client.set_parameters("command_arbiter", {"active_controller": "pid"})[0]
    assert not ok and "is it running?" in reason
    assert arb.running
