"""The graph on two hosts: the robot (sim_node, real time, watchdog on) in one network namespace,
the controller side (trajectory_publisher + pid_controller) in another, joined by a veth pair,
each with config/fastdds_two_hosts.xml on its own veth address (unicast discovery, no multicast,
no shared memory). Checked: every DDS socket is on the veth address of its own namespace; the loop
closes over the link and tracks the circle; cutting the link makes the robot hold (watchdog) with
ERROR on /diagnostics; restoring it resumes tracking. The observer is a GraphClient in the
robot's namespace (tests/_netns.py). Skipped where namespaces cannot be made (needs root)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest
from _netns import Host, NetnsUnavailableError, Observer, make_hosts, remove_hosts, udp_sockets

from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.model.robot import load_robot
from cdpr_ros.orchestration.graph import Graph, NodeProcess, wait_until
from cdpr_ros.reference.trajectories import make_timed

pytestmark = pytest.mark.ros
PERIOD = 0.1  # the PID's 10 Hz
COMMAND_TIMEOUT = 2.5 * PERIOD  # sim_node's watchdog
START = [0.5, 0.0, 1.0]  # the circle's start
WINDOW = 7.5  # s of the circle tracked before the cut (the robot still moving at the cut)
HOLD_MARGIN = 0.15  # s beyond the watchdog timeout: a 10 ms state tick, delivery, a loaded CPU
ERROR = 2  # diagnostic_msgs/DiagnosticStatus.ERROR


@pytest.fixture
def hosts():
    """(robot, controller) namespaces, deleted after the test whatever happens."""
    try:
        made = make_hosts()
    except NetnsUnavailableError as exc:
        pytest.skip(f"cannot make network namespaces: {exc}")
    try:
        yield made
    finally:
        remove_hosts(made)


def node(graph: Graph, host: Host, name: str, env: dict, log_dir, **kwargs) -> NodeProcess:
    return graph.add(NodeProcess(name, env=host.env(env), log_dir=log_dir, prefix=host.prefix,
                                 **kwargs))


def rms_at_commands(obs: Observer, t0: int, window: float) -> float:
    """RMS of |p - p_ref| at the control instants (the stamps of the commands) in the window."""
    traj = make_timed("circle")
    by_stamp = {s["s"]: np.array(s["p"]) for s in list(obs.events["state"])}
    stamps = [c["s"] for c in list(obs.events["cmd"]) if t0 <= c["s"] <= t0 + window * 1e9]
    assert len(stamps) >= 0.9 * window / PERIOD, "the controller did not keep its rate"
    errors = [np.linalg.norm(by_stamp[s] - traj.sample((s - t0) * 1e-9).position)
              for s in stamps if s in by_stamp]
    assert len(errors) > 0.8 * len(stamps)
    return float(np.sqrt(np.mean(np.square(errors))))


def held(obs: Observer, since: float) -> list[dict]:
    """States received after ``since`` (monotonic) with zero velocity."""
    return [s for s in list(obs.events["state"]) if s["t"] > since and not any(s["v"])]


def sim_diag(obs: Observer) -> dict:
    return obs.events["diag"][-1] if obs.events["diag"] else {"level": -1, "values": {}}


def check_sockets(robot: Host, ctl: Host, pids: dict[str, set[int]]) -> None:
    """Each process has UDP sockets in its own namespace and every UDP socket there is on that
    host's veth address; none of the processes has a socket outside the namespaces."""
    for host in (robot, ctl):
        sockets = host.udp_sockets()
        assert {pid for _, p in sockets for pid in p} >= pids[host.ns], (
            f"a process in {host.ns} has no UDP socket: {sockets}")
        wrong = [addr for addr, _ in sockets if addr.rsplit(":", 1)[0] != host.address]
        assert not wrong, f"UDP sockets in {host.ns} not on {host.address}: {wrong}"
    everyone = pids[robot.ns] | pids[ctl.ns]
    outside = [(addr, p) for addr, p in udp_sockets() if p & everyone]
    assert not outside, f"sockets outside the namespaces: {outside}"


def test_robot_and_controller_on_two_hosts(hosts, ros_env, tmp_path):
    robot, ctl = hosts
    # the same PID, trajectory and window offline (before the graph: the window is timed)
    offline = run_timed(PIDController(load_robot(), load_gains(None, PERIOD)), load_robot(),
                        make_timed("circle"), dt=PERIOD)
    ref = float(np.sqrt(np.mean(np.square(offline.errors[offline.times <= WINDOW]))))
    with Graph() as graph:
        obs = Observer(robot, ros_env, tmp_path / "observer.log")

        def seen() -> str:
            """What the observer has discovered and where every DDS socket is (on a timeout)."""
            return (f"the observer sees nodes {obs.request('node_names')}; UDP sockets: "
                    f"{robot.ns} {robot.udp_sockets()}, {ctl.ns} {ctl.udp_sockets()}")

        def until(predicate: Callable[[], object], timeout: float, what: str) -> None:
            def check() -> bool:
                obs.check_running()
                return bool(predicate())
            wait_until(check, timeout, what, graph, describe=seen)

        try:
            sim = node(graph, robot, "sim_node", ros_env, tmp_path, params={
                "initial_position": START, "expected_command_period": PERIOD,
                "watchdog": True, "command_timeout": COMMAND_TIMEOUT, "marker_rate": 0.0})
            pid = node(graph, ctl, "pid_controller", ros_env, tmp_path,
                       params={"control_rate": 1 / PERIOD})
            traj = node(graph, ctl, "trajectory_publisher", ros_env, tmp_path,
                        params={"trajectory": "circle", "running": False})
            # commands computed on the controller host from the robot's states, seen on the
            # robot host: the loop is closed over the link
            until(lambda: len(obs.events["cmd"]) > 10, 60, "the PID driving the sim")

            # (a) the circle, tracked over the link
            # the observer must hear the circle from its first setpoint (latched, depth 1: a
            # reader matched late gets a later one only, and the reference's phase is lost)
            # (discovery over the unicast peers: > 30 s once in a full CI run, as for the
            # service below; the loop itself was already closed)
            until(lambda: obs.request("count_publishers", topic="/cdpr/setpoint") > 0, 60,
                  "the observer to discover the trajectory publisher")
            time.sleep(0.5)  # discovered, then matched
            # the service across the link: discovery of a service's two endpoints over unicast
            # peers took > 10 s once in a full CI run (the topics were long matched)
            assert obs.request("set_parameters", timeout=60.0, node="trajectory_publisher",
                               values={"running": True}, service_timeout=45.0) == [[True, ""]]

            def circle_start() -> dict | None:
                """The circle's first setpoint (not a latched one from before it started)."""
                return next((sp for sp in list(obs.events["sp"])
                             if sp["trajectory"] == "circle" and sp["index"] == 0), None)

            until(circle_start, 10, "the circle's first setpoint")
            # all four processes talk DDS now: where are their sockets?
            check_sockets(robot, ctl, {robot.ns: {sim.proc.pid, obs.proc.pid},
                                       ctl.ns: {pid.proc.pid, traj.proc.pid}})
            start = circle_start()
            assert start is not None
            t0 = start["s"]
            states = obs.events["state"]  # empty until the observer's reader has matched
            until(lambda: bool(states) and states[-1]["s"] > t0 + WINDOW * 1e9, 20,
                  f"{WINDOW} s of the circle")
            live = rms_at_commands(obs, t0, WINDOW)
            print(f"tracking RMS over {WINDOW} s: {live * 1e3:.2f} mm over the link, "
                  f"{ref * 1e3:.2f} mm offline")
            # the same loop as on one host: within 20 % (+1 mm) of the offline run's error
            assert live <= 1.2 * ref + 0.001, (live, ref)

            # (b) cut the link on the controller host: the robot holds within its watchdog time
            until(lambda: np.linalg.norm(obs.events["state"][-1]["v"]) > 0.1, 2,
                  "the robot moving (not held) before the cut")
            ctl.set_link(False)
            cut = time.monotonic()
            until(lambda: held(obs, cut), 2, "a held state after the cut")
            first_held = held(obs, cut)[0]["t"]
            last_cmd = max(c["t"] for c in list(obs.events["cmd"]))
            print(f"held {first_held - cut:.3f} s after the cut, "
                  f"{first_held - last_cmd:.3f} s after the last command")
            assert first_held - cut <= COMMAND_TIMEOUT + HOLD_MARGIN
            assert first_held - last_cmd <= COMMAND_TIMEOUT + HOLD_MARGIN
            until(lambda: sim_diag(obs)["level"] == ERROR, 1, "ERROR on /diagnostics")
            values = sim_diag(obs)["values"]
            assert values["watchdog"] == "holding"
            assert values["watchdog_trips"] == "1", (
                f"the watchdog had tripped before the cut (a starved sim?): {values}")
            time.sleep(0.5)
            frozen = np.array([s["p"] for s in held(obs, first_held - 1e-6)])
            after = [s for s in list(obs.events["state"]) if s["t"] >= first_held]
            assert len(frozen) == len(after) > 30  # every state since: velocity 0
            assert np.ptp(frozen, axis=0).max() == 0.0  # braked, not swinging
            assert last_cmd < cut + 0.05  # nothing crossed the cut link

            # (c) the link back: commands arrive again, the robot resumes and tracks
            ctl.set_link(True)
            restored = time.monotonic()

            def tracking() -> bool:
                recent = [s for s in list(obs.events["state"]) if s["t"] > time.monotonic() - 0.3]
                if not recent or held(obs, time.monotonic() - 0.3):
                    return False
                setpoint = np.array(obs.events["sp"][-1]["p"])
                return bool(np.linalg.norm(np.array(recent[-1]["p"]) - setpoint) < 0.02)
            until(tracking, 15, "tracking after the link is back")
            until(lambda: sim_diag(obs)["values"].get("watchdog") != "holding", 3,
                  "the watchdog released")
            print(f"tracking again {time.monotonic() - restored:.1f} s after the link is back")
            graph.check_running()
        finally:
            obs.close()
