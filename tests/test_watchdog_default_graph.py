"""The robot's watchdog with default parameters (no ``command_timeout``, no
``expected_command_period``), real processes over real DDS: it learns the controller's period,
holds a killed 10 Hz controller within 3 periods + 0.1 s and a 100 Hz one within 0.05 s, and a
rate change of the controller or a controller switch through the arbiter does not trip it;
servo_driver learns the same way.

Above 10 Hz the robot, its controllers and the arbiter run at ``thread_priority``
(SCHED_FIFO), as on the robot's PC (README, Real-time scheduling): on the normal scheduler of a
loaded 2-core host (load 13) a 100 Hz controller's commands came 40 ms apart at times and a
50 Hz one's through the arbiter 52 ms, which a watchdog that holds within 2.5 periods must hold
on. The 10 Hz tests run on the normal scheduler.

The hold is measured by the robot itself: the ``last_command_age`` of the ``/diagnostics``
report it publishes at the moment it holds (its monotonic time since the last valid command),
and, from the stamps it publishes, the first braked state after the last command's stamp."""

from __future__ import annotations

import time

import numpy as np
import pytest
from cdpr_msgs.msg import CableForces, EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.ros.conversions import stamp_to_ns, xyz
from cdpr_ros.safety.command_period import AUTO_TIMEOUT_S, MIN_TIMEOUT_S, WINDOW

pytestmark = pytest.mark.ros
START = [0.5, 0.0, 1.0]
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
SIM = {"initial_position": START, "marker_rate": 0.0}  # the watchdog's parameters: defaults
REALTIME_SIM = dict(SIM, thread_priority=50)
REALTIME_PID = {"thread_priority": 45}
ERROR = 2


def node(graph, name: str, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))


def kill(graph, proc: NodeProcess) -> None:
    """kill -9, reaped, and no longer one of the graph's nodes that must be running."""
    assert proc.proc is not None
    proc.proc.kill()
    proc.proc.wait()
    graph.nodes.remove(proc)


def reports(diags: list, name: str, after: float = 0.0) -> list[tuple[float, int, dict]]:
    """(receive time, level, values) of each ``name`` status received after ``after``."""
    return [(t, int(s.level[0]), {kv.key: kv.value for kv in s.values})
            for t, msg in list(diags) if t > after for s in msg.status if s.name == name]


def newest(diags: list, name: str) -> dict[str, str]:
    found = reports(diags, name)
    return found[-1][2] if found else {}


def newest_at(diags: list, name: str) -> tuple[float, dict[str, str]]:
    """The newest report and when it was received."""
    t, _, values = reports(diags, name)[-1]
    return t, values


def hold_report(diags: list, name: str, trips: int, graph) -> dict[str, str]:
    """The robot's report of its watchdog trip number ``trips + 1`` (published as it holds)."""
    def found() -> list:
        return [v for _, level, v in reports(diags, name) if level == ERROR
                and v["watchdog"] == "holding" and int(v["watchdog_trips"]) > trips]
    wait_until(lambda: bool(found()), 5, f"{name}'s watchdog hold", graph)
    return found()[0]


def kill_and_wait_for_the_hold(graph, diags: list, pid: NodeProcess,
                               name: str = "cdpr/sim_node") -> dict[str, str]:
    """kill -9 the controller; the robot's report as it holds."""
    trips = int(newest(diags, name)["watchdog_trips"])
    kill(graph, pid)
    return hold_report(diags, name, trips, graph)


def settled(diags: list, name: str, commands: int, graph,
            timeout: float = 60) -> tuple[float, dict[str, str]]:
    """The robot's report once it has applied ``commands`` more commands than at first, and
    when it was received."""
    def applied() -> int:
        return int(newest(diags, name).get("commands", "0"))
    wait_until(lambda: applied() > 0, timeout, f"{name} applying commands", graph)
    start = applied()
    wait_until(lambda: applied() >= start + commands, timeout, f"{commands} commands", graph)
    return newest_at(diags, name)


def moving(states: list, graph) -> None:
    wait_until(lambda: bool(states) and np.linalg.norm(xyz(states[-1][1].velocity)) > 0.05, 30,
               "the end effector on the circle", graph)


def braked_after(states: list, stamp_ns: int) -> float:
    """Seconds from ``stamp_ns`` to the first state stamped after it with zero velocity."""
    for _, m in list(states):
        stamp = stamp_to_ns(m.header.stamp)
        if stamp > stamp_ns and not np.any(xyz(m.velocity)):
            return (stamp - stamp_ns) * 1e-9
    raise AssertionError("no braked state after the last command")


def kill_and_measure(graph, diags: list, states: list, commands: list,
                     pid: NodeProcess) -> tuple[float, float]:
    """kill -9 the controller: the hold's last_command_age and the first braked state's time
    after the last command's stamp, both in s."""
    report = kill_and_wait_for_the_hold(graph, diags, pid)
    age = float(report["last_command_age"])
    held = time.monotonic()
    wait_until(lambda: any(t > held + 0.1 for t, _ in list(states)), 5, "states", graph)
    braked = braked_after(states, stamp_to_ns(commands[-1][1].header.stamp))
    print(f"held {age:.3f} s after the last valid command, braked state {braked:.3f} s after "
          f"its stamp; {report}")
    return age, braked


def check_learned(report: tuple[float, dict[str, str]], commands: list, rate: float) -> None:
    """A report (received at its time) of a timeout learned from a controller at ``rate``:
    2.5 learned periods (clamped), the period the median gap between the stamps of the last
    WINDOW commands the test saw (the same stream) before it."""
    received, values = report
    assert values["command_timeout_source"] == "learned", values
    period, timeout = float(values["command_period"]), float(values["command_timeout"])
    assert timeout == pytest.approx(min(AUTO_TIMEOUT_S, max(MIN_TIMEOUT_S, 2.5 * period)),
                                    rel=1e-3)
    stamps = [stamp_to_ns(m.header.stamp) for t, m in list(commands) if t <= received]
    assert period == pytest.approx(np.median(np.diff(stamps[-WINDOW - 1:])) * 1e-9, rel=0.2)
    assert 0.5 / rate < period < 2 / rate  # that controller's


def test_a_killed_10_hz_controller_is_held_within_3_periods_and_a_tenth(graph, client):
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    node(graph, "sim_node", params=SIM)
    pid = node(graph, "pid_controller", params={"control_rate": 10.0})
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "period": 8.0})
    moving(states, graph)
    before = settled(diags, "cdpr/sim_node", 30, graph)
    age, braked = kill_and_measure(graph, diags, states, commands, pid)
    assert age <= 3 * 0.1 + 0.1
    assert braked <= 3 * 0.1 + 0.1
    assert before[1]["watchdog_trips"] == "0"
    check_learned(before, commands, 10.0)


def test_100_hz_rate_changes_do_not_trip_and_a_kill_is_held_within_50_ms(graph, client):
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    node(graph, "sim_node", params=REALTIME_SIM)
    pid = node(graph, "pid_controller", params=dict(REALTIME_PID, control_rate=100.0))
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "period": 8.0})
    moving(states, graph)
    fast = settled(diags, "cdpr/sim_node", 300, graph)
    client.wait_for_service(SetParameters, "pid_controller/set_parameters")
    changes = []
    for rate, n in ((10.0, 30), (100.0, 300)):  # down 10x, then up 10x
        assert client.set_parameters("pid_controller", {"control_rate": rate}) == [(True, "")]
        changes.append((rate, settled(diags, "cdpr/sim_node", n, graph)))
    age, braked = kill_and_measure(graph, diags, states, commands, pid)
    assert age <= 0.05
    assert braked <= 0.05
    assert fast[1]["watchdog_trips"] == "0"
    check_learned(fast, commands, 100.0)
    for rate, report in changes:
        print(f"at {rate} Hz: {report[1]}")
        assert report[1]["watchdog_trips"] == "0", f"the change to {rate} Hz tripped"
        check_learned(report, commands, rate)


def test_an_arbiter_switch_between_rates_does_not_trip(graph, client):
    """pid at 50 Hz -> pid_b at 10 Hz -> pid through command_arbiter's parameter: pid_b's
    first command comes up to 0.1 s after the switch, twice pid's learned timeout."""
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    node(graph, "sim_node", params=REALTIME_SIM)
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "period": 8.0})
    for name, rate in (("pid", 50.0), ("pid_b", 10.0)):
        node(graph, "pid_controller", node_name=name,
             params=dict(REALTIME_PID, control_rate=rate, controller_name=name,
                         output_topic=f"cdpr/{name}/cable_forces"))
    node(graph, "command_arbiter", params=dict(REALTIME_PID, controllers=["pid", "pid_b"],
                                               active_controller="pid"))
    first = settled(diags, "cdpr/sim_node", 150, graph)
    client.wait_for_service(SetParameters, "command_arbiter/set_parameters")
    switches = []
    for name, rate, n in (("pid_b", 10.0, 30), ("pid", 50.0, 150)):
        assert client.set_parameters("command_arbiter", {"active_controller": name}) == \
            [(True, "")]
        switches.append((name, rate, settled(diags, "cdpr/sim_node", n, graph)))
    assert first[1]["watchdog_trips"] == "0"
    check_learned(first, commands, 50.0)
    for name, rate, report in switches:
        print(f"{name} at {rate} Hz: {report[1]}")
        assert report[1]["controller"] == name
        assert report[1]["watchdog_trips"] == "0", f"the switch to {name} tripped"
        check_learned(report, commands, rate)


def test_servo_driver_learns_the_same_timeout(graph, client):
    """servo_driver (simulated bus) with default watchdog parameters behind state_estimator:
    the same learned period and timeout, and a killed 10 Hz controller held as sim_node holds
    it."""
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    commands = client.collect(CableForces, "cdpr/cable_forces", DEEP)
    node(graph, "servo_driver", params={"initial_position": START, "autostart": True})
    node(graph, "state_estimator")
    pid = node(graph, "pid_controller", params={"control_rate": 10.0})
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "period": 8.0})
    before = settled(diags, "cdpr/servo_driver", 30, graph)
    report = kill_and_wait_for_the_hold(graph, diags, pid, "cdpr/servo_driver")
    age = float(report["last_command_age"])
    print(f"held {age:.3f} s after the last valid command; {report}")
    assert age <= 3 * 0.1 + 0.1
    assert before[1]["watchdog_trips"] == "0"
    check_learned(before, commands, 10.0)
