"""The controllers' own diagnostics and the policy's rate check, with real processes over real
DDS (isolated domain): a PID beside a running sim reports OK at its rate; the sim killed -9, it
goes STALE and stays alive; a policy run off its trained period warns (``/diagnostics`` WARN and
a log line) and with ``strict_rate`` refuses to start and refuses such a ``set_parameters``."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cdpr_ros.nodes.controller_node import DIAGNOSTICS_WINDOW
from cdpr_ros.orchestration.graph import NodeProcess, wait_until

pytestmark = pytest.mark.ros
DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
OK, WARN, STALE = (DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.STALE[0])
RATE = 20.0  # Hz: not the default 10, and off trpo's trained 0.1 s
MISMATCH = "control period 0.05 s (control_rate 20 Hz) differs from the trained dt 0.1 s of " \
           "policy 'trpo' (control_rate 10 Hz)"


def node(graph, name: str, **params) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, params=params))


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def statuses(diags: list, name: str, after: float = 0.0) -> list[DiagnosticStatus]:
    return [s for t, msg in list(diags) if t >= after for s in msg.status if s.name == name]


def first_status(diags: list, name: str, predicate: Callable[[DiagnosticStatus], bool],
                 timeout: float, what: str, graph, after: float = 0.0) -> DiagnosticStatus:
    found: list[DiagnosticStatus] = []

    def seen() -> bool:
        found[:] = [s for s in statuses(diags, name, after) if predicate(s)][:1]
        return bool(found)

    wait_until(seen, timeout, what, graph)
    return found[0]


def test_pid_reports_its_loop_and_goes_stale_when_the_sim_is_killed(graph, client):
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    sim = node(graph, "sim_node", marker_rate=0.0)
    pid = node(graph, "pid_controller", control_rate=RATE)
    # OK over a window full of cycles: the achieved rate is (n - 1) / span of the window's n
    # cycles, and over its first few a timer that keeps its phase after a late first cycle
    # reads high (22.6 Hz from 6 cycles in a CI run: one short interval in five); over 36 and
    # more, one such interval is within 3 %
    full = 0.9 * RATE * DIAGNOSTICS_WINDOW
    ok = first_status(diags, "cdpr/pid_controller",
                      lambda s: s.level[0] == OK and int(values(s)["recent_cycles"]) >= full, 30,
                      "pid_controller diagnostics OK over a full window", graph)
    v = values(ok)
    print(f"OK: {ok.message}; {v}")
    assert abs(float(v["achieved_rate_hz"]) - RATE) <= 0.1 * RATE
    assert v["nominal_rate_hz"] == "20" and v["controller_name"] == "pid"
    assert int(v["recent_cycles"]) >= 2 and int(v["cycles"]) >= int(v["recent_cycles"])
    assert 0 < float(v["compute_p50_ms"]) <= float(v["compute_p99_ms"]) \
        <= float(v["compute_max_ms"])
    assert float(v["compute_p99_ms"]) <= 0.5 * 1e3 / RATE  # else it would not be OK
    assert v["recent_missed_periods"] == "0" and float(v["last_state_age_s"]) < 0.5
    # its own view of its sources: the sim, and no trajectory_publisher yet, then one
    assert v["state_publishers"] == "1" and v["setpoint_publishers"] == "0"
    started = time.monotonic()
    node(graph, "trajectory_publisher")
    first_status(diags, "cdpr/pid_controller",
                 lambda s: values(s).get("setpoint_publishers") == "1", 15,
                 "pid_controller to see the trajectory_publisher", graph, after=started)

    assert sim.proc is not None
    sim.proc.kill()  # kill -9
    sim.proc.wait()
    graph.nodes.remove(sim)
    killed = time.monotonic()
    stale = first_status(diags, "cdpr/pid_controller", lambda s: s.level[0] == STALE,
                         2.0 + 1.0 + 3.0, "pid_controller diagnostics STALE", graph,
                         after=killed)  # window + the 1 Hz period + slack
    print(f"STALE {time.monotonic() - killed:.1f} s after the kill: {stale.message}")
    assert "nothing computed within 2 s (no state for" in stale.message
    assert values(stale)["recent_cycles"] == "0"
    # nothing computed for 2 s; the last state can be a period younger than the last cycle
    assert float(values(stale)["last_state_age_s"]) > 2.0 - 2.0 / RATE
    again = time.monotonic()
    first_status(diags, "cdpr/pid_controller", lambda s: s.level[0] == STALE, 3.0,
                 "diagnostics still coming", graph, after=again)
    assert pid.running  # alive and idle


def test_policy_off_its_trained_period_warns(graph, client):
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    policy = node(graph, "policy_controller", control_rate=RATE)  # trpo: dt 0.1 s
    warn = first_status(diags, "cdpr/policy_controller", lambda s: s.level[0] == WARN, 30,
                        "policy_controller diagnostics WARN", graph)
    assert MISMATCH in warn.message
    assert values(warn)["trained_dt_s"] == "0.1" and values(warn)["multi_rate"] == "False"
    wait_until(lambda: any("WARN" in line and MISMATCH in line
                           for line in policy.log().splitlines()), 5, "the WARNING line", graph)

    assert client.set_parameters("policy_controller", {"control_rate": 10.0}) == [(True, "")]
    changed = time.monotonic()
    fixed = first_status(diags, "cdpr/policy_controller", lambda s: True, 3.0,
                         "diagnostics after the change", graph, after=changed + 0.05)
    assert "differs" not in fixed.message and fixed.level[0] == STALE  # no sim: idle
    assert "control period 0.1 s matches the policy 'trpo'" in policy.log()


def test_strict_rate_refuses_the_start_and_a_mismatching_change(graph, client):
    refused = NodeProcess("policy_controller", env=graph.env,
                          params={"control_rate": RATE, "strict_rate": True})
    out = subprocess.run(refused.args, env=graph.env, capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 1, out.stderr
    errors = [line for line in out.stderr.splitlines() if "error" in line]
    assert len(errors) == 1, out.stderr
    assert "strict_rate" in errors[0] and MISMATCH in errors[0], errors[0]

    node(graph, "policy_controller", control_rate=10.0, strict_rate=True)
    (ok, reason), = client.set_parameters("policy_controller", {"control_rate": RATE},
                                          timeout=30)
    assert not ok and reason.startswith("strict_rate: ") and MISMATCH in reason, reason
    (ok, reason), = client.set_parameters("policy_controller", {"policy": "ppo_track_slow"})
    assert not ok and "trained dt 0.3 s" in reason and "control_rate 10 Hz" in reason, reason
    assert client.get_parameters("policy_controller", ["control_rate", "policy"]) == [
        10.0, "trpo"]
    assert client.set_parameters("policy_controller", {"strict_rate": False}) == [(True, "")]
    assert client.set_parameters("policy_controller", {"control_rate": RATE}) == [(True, "")]
    (ok, reason), = client.set_parameters("policy_controller", {"strict_rate": True})
    assert not ok and MISMATCH in reason, reason
    graph.check_running()
