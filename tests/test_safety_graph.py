"""The safety layer at the robot boundary with real processes over real DDS (isolated domain):
watchdog hold on a killed controller and resume on its restart, 5 kHz floods, e-stop latch and
reset, stale / future / old / wrong stamps, and the workspace guard (floor)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from _figures import record
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from cdpr_ros.model.robot import load_robot
from cdpr_ros.orchestration.graph import GraphClient, NodeProcess, wait_until
from cdpr_ros.realtime import scheduling_of
from cdpr_ros.ros.contract import COMMAND_QOS, ESTOP_QOS
from cdpr_ros.ros.conversions import ns_to_stamp, stamp_to_ns, xyz

pytestmark = pytest.mark.ros
ROBOT = load_robot()
START = [0.5, 0.0, 1.0]
PERIOD = 0.1  # the controllers' 10 Hz
STATE_RATE = 100.0
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
SIM = {"initial_position": START, "expected_command_period": PERIOD, "marker_rate": 0.0}

FLOOD = r"""
import json, sys, time
import rclpy
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import CableForces
from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC
rclpy.init()
node = rclpy.create_node("flood")
pub = node.create_publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)
end = time.monotonic() + 10
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.01)
sent, span = [], []
for tensions, seconds in json.loads(sys.argv[1]):
    msg = CableForces(tensions=[float(x) for x in tensions], controller="flood")
    start, n = time.monotonic(), 0
    while (now := time.monotonic()) < start + seconds:
        if n < 5000 * (now - start):
            ns = time.time_ns()
            msg.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            pub.publish(msg)
            span[1:] = [ns] if span else [ns, ns]
            n += 1
        else:
            time.sleep(0.0002)
    sent.append(n)
print(json.dumps({"sent": sent, "span_ns": span}))
node.destroy_node()
rclpy.shutdown()
"""


def node(graph, name, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=graph.env, log_dir=graph.log_dir, **kwargs))


def sim_status(diags: list) -> tuple[int, dict[str, str]]:
    """The newest sim_node status: level and values."""
    for _, msg in reversed(diags):
        for status in msg.status:
            if status.name == "cdpr/sim_node":
                return status.level[0], {kv.key: kv.value for kv in status.values}
    return -1, {}


def sim_reports(diags: list) -> list[tuple[int, dict[str, str]]]:
    """Every sim_node report: (its stamp, system clock ns; its values)."""
    return [(stamp_to_ns(msg.header.stamp), {kv.key: kv.value for kv in status.values})
            for _, msg in list(diags) for status in msg.status if status.name == "cdpr/sim_node"]


FIFO_PID_SHARE, FIFO_HOLDS = 0.9, 0
"""Beside the 5 kHz flood, with the sim (50) and the PID (45) under SCHED_FIFO, as on the
robot's PC: the PID applies >= 90 % of its periods over the flood and the watchdog never
holds (before SCHED_FIFO: 90 % and no hold). Both preempt the flood and its publisher, normal
processes; measured, 3 runs at load average 3-5 on 2 cores (the flood at 3.9-5 kHz): 99.4,
99.6 and 99.4 % (70 commands in about 7 s, none missed), no hold. The share is counted between
the sim's last report before the flood's first command and its first report after the last
(1 Hz reports, so up to 2 s of 100 % around a 6 s flood: a 90 % share means >= 87 % during
it; the earlier count, over the flood's start-up too, read up to 116 %)."""
NORMAL_PID_SHARE, NORMAL_HOLDS = 0.75, 1
"""The same on the normal scheduler (a machine that refuses SCHED_FIFO), where the flood takes
the PID's CPU: 83 % once in a full CI run and one watchdog hold (the PID starved > 0.25 s),
90 % and more on a quiet machine (measured before SCHED_FIFO, with the share diluted by the
flood's start-up)."""


def stamp_now(offset_s: float = 0.0) -> Time:
    return ns_to_stamp(time.time_ns() + int(offset_s * 1e9), Time)


def held(states: list, since: float) -> list:
    """States received after ``since`` with zero velocity."""
    return [(t, m) for t, m in states if t > since and not np.any(xyz(m.velocity))]


def test_watchdog_floods_and_estop_with_a_real_controller(graph, client):
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    # its own client, closed before the floods: this process would take 5 kHz too otherwise
    watch = GraphClient("command_watch")
    commands = watch.collect(CableForces, "cdpr/cable_forces", DEEP)
    setpoints = client.collect(TrajectorySetpoint, "cdpr/setpoint", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    # the robot's side and its controller at thread_priority, as on the robot's PC (README,
    # Real-time scheduling): the 5 kHz floods below come from another process on the same 2
    # cores, and on the normal scheduler they starved the PID for > 0.25 s 1 to 2 times a run
    sim = node(graph, "sim_node", params=dict(SIM, thread_priority=50))
    pid = node(graph, "pid_controller", params={"control_rate": 1 / PERIOD, "thread_priority": 45})
    node(graph, "trajectory_publisher", params={"trajectory": "circle", "running": False})
    wait_until(lambda: len(commands) > 10, 60, "the PID driving the sim", graph)
    assert client.set_parameters("trajectory_publisher", {"running": True}) == [(True, "")]
    time.sleep(2.5)  # moving on the circle

    # --- kill -9 of the controller: hold within 3 periods, ERROR, restart: tracking resumes
    assert np.linalg.norm(xyz(states[-1][1].velocity)) > 0.05
    pid.proc.kill()
    pid.proc.wait()
    last_cmd = stamp_to_ns(commands[-1][1].header.stamp)
    killed_at = time.monotonic()
    wait_until(lambda: held(states, killed_at), 2, "a held state")
    first_held = stamp_to_ns(held(states, killed_at)[0][1].header.stamp)
    hold_s = (first_held - last_cmd) * 1e-9
    print(f"hold {hold_s:.3f} s after the last command")
    record("hold_after_last_command", hold_s, "s", f"<= {3 * PERIOD + 0.05:g}")
    assert hold_s <= 3 * PERIOD + 0.05  # 2.5 periods + a state tick + delivery on 2 cores
    wait_until(lambda: sim_status(diags)[0] == DiagnosticStatus.ERROR[0], 2, "ERROR")
    assert sim_status(diags)[1]["watchdog"] == "holding"
    time.sleep(0.5)
    frozen = np.array([xyz(m.position) for _, m in held(states, killed_at)])
    assert len(frozen) > 40 and np.ptp(frozen, axis=0).max() == 0.0  # locked, not swinging
    record("held_states_frozen", len(frozen), "states", "> 40, position spread 0")
    watch.close()
    pid.start()
    restarted = time.monotonic()

    def tracking() -> bool:
        recent = [m for t, m in states if t > time.monotonic() - 0.3]
        if not recent or not setpoints or held(states, time.monotonic() - 0.3):
            return False
        return float(np.linalg.norm(xyz(recent[-1].position)
                                    - xyz(setpoints[-1][1].position))) < 0.02
    wait_until(tracking, 30, "tracking after the restart", graph)
    print(f"tracking again {time.monotonic() - restarted:.1f} s after the restart")
    record("tracking_again_after_restart", time.monotonic() - restarted, "s", "< 30")
    wait_until(lambda: sim_status(diags)[0] == DiagnosticStatus.OK[0], 5, "OK again", graph)

    # --- 5 kHz floods of [-1]*4 then NaN beside the real PID
    realtime = all(("SCHED_FIFO", prio) in scheduling_of(n.proc.pid)
                   for n, prio in ((sim, 50), (pid, 45)))
    t0 = time.time_ns()
    flood = subprocess.run(
        [sys.executable, "-c", FLOOD, json.dumps([[[-1.0] * 4, 3.0], [[float("nan")] * 4, 3.0]])],
        env=graph.env, capture_output=True, text=True, timeout=40)
    assert flood.returncode == 0, flood.stderr
    flood_out = json.loads(flood.stdout.splitlines()[-1])
    flood_sent, (f0, f1) = flood_out["sent"], flood_out["span_ns"]  # per phase, each 3 s
    rates = [n / 3.0 for n in flood_sent]
    t1 = time.time_ns()
    wait_until(lambda: sim_reports(diags)[-1][0] >= f1, 3, "the sim's report after the flood")
    reports = sim_reports(diags)
    s0, before = [r for r in reports if r[0] <= f0][-1]
    s1, after = next(r for r in reports if r[0] >= f1)
    window = [m for _, m in states if t0 + 0.5e9 <= stamp_to_ns(m.header.stamp) <= t1 - 0.5e9]
    state_rate = len(window) / ((t1 - t0) * 1e-9 - 1.0)
    pid_applied = int(after["commands"]) - int(before["commands"])
    pid_share = pid_applied * PERIOD / ((s1 - s0) * 1e-9)
    holds = int(after["watchdog_trips"]) - int(before["watchdog_trips"])
    rejected = [int(after[k]) - int(before[k])
                for k in ("rejected_out_of_range", "rejected_non_finite")]
    print(f"flood sent {flood_sent} ({rates[0]:.0f} and {rates[1]:.0f} Hz, paced at 5 kHz): "
          f"state rate {state_rate:.1f} Hz, PID applied {pid_applied} ({pid_share:.1%} of "
          f"its periods), {holds} watchdog holds, rejected {rejected[0]} out of range, "
          f"{rejected[1]} NaN; {'SCHED_FIFO' if realtime else 'normal scheduler'}")
    # The flood runs as fast as this machine lets it, up to 5 kHz (2.8 to 5 kHz measured on
    # machines of this kind); what it achieved is the load. Each phase's commands that reached
    # the robot were rejected for that phase's reason (none applied: ``commands`` counts the
    # PID's), and they outnumbered the PID's by 10 to 1 at least, or this was no flood.
    assert all(0 < r <= n for r, n in zip(rejected, flood_sent, strict=True)), (rejected,
                                                                               flood_sent)
    assert min(rejected) >= 10 * pid_applied / 2, (rejected, pid_applied)
    assert state_rate >= 0.95 * STATE_RATE
    z = [xyz(m.position)[2] for m in window]
    assert min(z) >= ROBOT.workspace.low[2]
    # the real PID still applied its periods, and its commands kept flowing (no watchdog
    # hold): FIFO_PID_SHARE and FIFO_HOLDS, or NORMAL_* on the normal scheduler
    share_bar, holds_bar = ((FIFO_PID_SHARE, FIFO_HOLDS) if realtime
                            else (NORMAL_PID_SHARE, NORMAL_HOLDS))
    assert pid_share >= share_bar, (pid_applied, (s1 - s0) * 1e-9)
    assert holds <= holds_bar, (before, after)
    assert not held(states, time.monotonic() - 0.5)
    for name, value, unit in [
            ("flood_rate_out_of_range", rates[0], "Hz"), ("flood_rate_nan", rates[1], "Hz"),
            ("flood_state_rate", state_rate, "Hz"),
            ("flood_pid_applied_share", pid_share, ""),
            ("flood_rejected_out_of_range", rejected[0], "commands"),
            ("flood_rejected_nan", rejected[1], "commands"),
            ("flood_watchdog_holds", holds, "")]:
        record(name, value, unit)

    # --- e-stop: latched by the topic, a false does nothing, the service; only a reset clears
    estop = client.publisher(Bool, "cdpr/estop", ESTOP_QOS)
    wait_until(lambda: estop.get_subscription_count() > 0, 10, "the e-stop subscriber")
    pressed = time.monotonic()
    estop.publish(Bool(data=True))
    wait_until(lambda: sim_status(diags)[1].get("estop") == "True", 2, "e-stop latched")
    assert sim_status(diags)[0] == DiagnosticStatus.ERROR[0]
    estop.publish(Bool(data=False))
    assert client.trigger("/sim_node/estop") == (True, "e-stop already latched")
    time.sleep(1.0)
    assert sim_status(diags)[1]["estop"] == "True"
    frozen = np.array([xyz(m.position) for t, m in states if t > pressed + 0.1])
    assert len(frozen) > 50 and np.ptp(frozen, axis=0).max() == 0.0  # nothing reached it
    assert client.trigger("/sim_node/reset_estop") == (True, "cleared: e-stop")
    wait_until(tracking, 10, "tracking after the reset", graph)
    graph.check_running()


def test_bad_stamps_are_rejected_and_counted_and_the_floor_holds(graph, client):
    states = client.collect(EndEffectorState, "cdpr/state", DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    node(graph, "sim_node", params=SIM)
    pub = client.publisher(CableForces, "cdpr/cable_forces", COMMAND_QOS)
    wait_until(lambda: pub.get_subscription_count() > 0 and states, 30, "sim", graph)

    def send(stamp: Time, tensions=(5.0,) * 4) -> None:
        msg = CableForces(tensions=list(tensions), controller="probe")
        msg.header.stamp = stamp
        pub.publish(msg)

    for stamp in (Time(), stamp_now(-3600), stamp_now(3600), stamp_now(-1.0), stamp_now(1.0)):
        send(stamp)
    wait_until(lambda: sim_status(diags)[1].get("rejected") == "5", 5, "5 rejections", graph)
    counts = sim_status(diags)[1]
    assert (counts["rejected_stale"], counts["rejected_future"], counts["commands"]) == (
        "3", "2", "0")
    for key in ("rejected_stale", "rejected_future", "commands"):
        record(key, int(counts[key]), "commands")
    assert np.all([not np.any(xyz(m.velocity)) for _, m in states])  # still braked
    send(stamp_now())  # valid: released
    send(stamp_now(-0.2))  # older than the last applied
    wait_until(lambda: sim_status(diags)[1].get("rejected_older_than_last") == "1", 5,
               "the older one rejected", graph)
    assert sim_status(diags)[1]["commands"] == "1"
    record("rejected_older_than_last", 1, "commands")

    # zero-ish tensions, in range and fresh: it falls to the floor margin and holds there
    floor = ROBOT.workspace.low[2] - 0.1
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        send(stamp_now(), (0.01,) * 4)
        time.sleep(0.02)
    wait_until(lambda: sim_status(diags)[1].get("workspace") == "fault", 2, "workspace fault",
               graph)
    assert sim_status(diags)[0] == DiagnosticStatus.ERROR[0]
    z = np.array([xyz(m.position)[2] for _, m in states])
    assert z.min() >= floor - 1e-12 and z[-1] == pytest.approx(floor, abs=1e-12)
    assert not np.any(xyz(states[-1][1].velocity))
    record("floor_stop_off_margin", float(abs(z[-1] - floor)), "m", "<= 1e-12")
    ok, message = client.trigger("/sim_node/reset")
    assert ok
    wait_until(lambda: np.allclose(xyz(states[-1][1].position), START), 2, "back at the start")
    assert sim_status(diags)[1]["workspace"] == "ok"


def test_lockstep_wrong_stamps_are_not_accepted_commands(graph, client):
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    node(graph, "sim_node", params=dict(SIM, lockstep=True, lockstep_timeout=30.0))
    pub = client.publisher(CableForces, "cdpr/cable_forces", DEEP)
    wait_until(lambda: pub.get_subscription_count() > 0, 30, "sim", graph)
    time.sleep(1.0)  # our writer sees the match before the sim's reader does: give it time
    for k in range(20):
        msg = CableForces(tensions=[5.0] * 4, controller="probe")
        msg.header.stamp = ns_to_stamp((k + 1) * 10**8, Time)  # the sim waits for stamp 0
        pub.publish(msg)
        time.sleep(0.01)  # not a burst: the sim's keep-last 10 would drop some
    wait_until(lambda: sim_status(diags)[1].get("rejected_wrong_stamp") == "20", 5,
               "20 wrong stamps", graph)
    assert sim_status(diags)[1]["commands"] == "0"
    assert sim_status(diags)[1]["watchdog"] == "off"
    record("rejected_wrong_stamp", 20, "commands")
