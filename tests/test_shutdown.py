"""Every node process is gone within a few seconds of SIGINT / SIGTERM, also after its peers
were kill -9'ed (issue #11: a restarted sim_node spun > 50 s in Fast DDS destroy_participant).

Real processes over real DDS (isolated domain: conftest.py). The bound's own mechanism (the
hard exit when the teardown is stuck) is checked with real stuck processes at the end.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from _figures import record

from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until
from cdpr_ros.paths import config_dir
from cdpr_ros.ros.shutdown import BACKSTOP_S, SHUTDOWN_GRACE_S

pytestmark = pytest.mark.ros

BOUND_S = SHUTDOWN_GRACE_S + 3.0  # the guard's grace plus margin for a loaded 2-core machine
FIXTURE_BAG = (Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "rosbag2"
               / "mcap_split_5files_std_string")
GROUP_A = ("sim_node", "command_arbiter", "bag_player")
GROUP_B = ("pid_controller", "policy_controller", "trajectory_publisher", "bag_recorder")


def start_all(graph: Graph, env: dict[str, str], tmp_path: Path) -> dict[str, NodeProcess]:
    cfg = config_dir()
    specs: dict[str, dict] = {
        "sim_node": {"params_file": cfg / "sim_node.yaml", "params": {"marker_rate": 0.0}},
        "pid_controller": {"params_file": cfg / "pid_controller.yaml"},
        "policy_controller": {"params_file": cfg / "policy_controller.yaml"},
        "trajectory_publisher": {"params_file": cfg / "trajectory_publisher.yaml"},
        "command_arbiter": {"params_file": cfg / "command_arbiter.yaml"},
        "bag_recorder": {"params": {"output": str(tmp_path / "bag"), "all": True}},
    }
    if FIXTURE_BAG.is_dir():
        specs["bag_player"] = {"params": {"bag": str(FIXTURE_BAG), "start_paused": True}}
    return {name: graph.add(NodeProcess(name, env=env, log_dir=tmp_path, **kw))
            for name, kw in specs.items()}


def wait_up(client: GraphClient, graph: Graph, names: list[str]) -> None:
    for name in names:
        wait_until(lambda n=name: bool(client.get_parameters(n, ["use_sim_time"], timeout=30.0)),
                   60.0, f"{name} up", graph)


@pytest.mark.parametrize("sig, killed", [
    (signal.SIGINT, ()),
    (signal.SIGTERM, ()),
    (signal.SIGTERM, GROUP_A),
    (signal.SIGINT, GROUP_B),
], ids=["SIGINT", "SIGTERM", "SIGTERM-after-A-killed", "SIGINT-after-B-killed"])
def test_every_node_exits_within_the_bound(sig, killed, tmp_path, ros_env):
    with Graph() as graph, GraphClient() as client:
        procs = start_all(graph, ros_env, tmp_path)
        wait_up(client, graph, list(procs))
        time.sleep(1.0)  # discovery settled, the recorder subscribed, traffic flowing
        for name in killed:
            if name in procs:
                procs[name].proc.send_signal(signal.SIGKILL)
                procs[name].proc.wait(5.0)
        time.sleep(0.5)
        stopped = {n: p for n, p in procs.items() if n not in killed}
        sent = time.monotonic()
        for p in stopped.values():
            p.proc.send_signal(sig)
        took: dict[str, float | None] = {}
        for name, p in stopped.items():
            try:
                p.proc.wait(max(BOUND_S - (time.monotonic() - sent), 0.1))
                took[name] = round(time.monotonic() - sent, 2)
            except subprocess.TimeoutExpired:
                took[name] = None
        slow = {n: t for n, t in took.items() if t is None}
        assert not slow, f"still running {BOUND_S} s after {sig.name}: {list(slow)}; {took}"
        record("slowest_exit", max(t for t in took.values() if t is not None), "s",
               f"< {BOUND_S:g}")
        if "bag_recorder" in stopped:  # its close ran: the bag is complete
            assert (tmp_path / "bag" / "metadata.yaml").is_file(), procs["bag_recorder"].log()


# ------------------------------------------------------------------- the hard exit, for real
STUCK = textwrap.dedent("""
    import re, sys, time
    import rclpy
    from cdpr_ros.ros.shutdown import ShutdownGuard
    rclpy.init()
    guard = ShutdownGuard("stuck", grace=1.0, close_limit=1.0)
    guard.watch(rclpy.get_default_context())
    rclpy.shutdown()  # what rclpy's SIGINT / SIGTERM handler does
    if sys.argv[1] == "gil":  # the teardown holds the GIL: only the C backstop can act
        guard.close(lambda: None)
        re.match(r"(a+)+$", "a" * 64 + "b")  # backtracks for ages without releasing the GIL
    elif sys.argv[1] == "close":  # a close that hangs gets close_limit more, then the exit
        guard.close(lambda: time.sleep(60))
    else:  # the teardown blocks in C with the GIL released
        guard.close(lambda: None)
        time.sleep(60)
    print("not reached")
""")


@pytest.mark.parametrize("how, within, line", [
    ("blocked", 1.0, "exiting hard"),
    ("close", 2.0, "exiting hard"),
    ("gil", 1.0 + BACKSTOP_S, "Timeout"),
])
def test_a_stuck_shutdown_exits_hard_with_one_line(how, within, line, ros_env):
    started = time.monotonic()
    out = subprocess.run([sys.executable, "-c", STUCK, how], env=ros_env, capture_output=True,
                         text=True, timeout=30)
    took = time.monotonic() - started
    assert out.returncode == 1, out.stderr
    assert line in out.stderr and "not reached" not in out.stdout
    assert within <= took < within + 5.0, took  # rclpy start-up included
    record("exit_after_start", took, "s", f"[{within:g}, {within + 5.0:g})")
