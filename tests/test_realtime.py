"""thread_priority: a node's whole process under SCHED_FIFO (real processes, real kernel
scheduling read back from /proc), a clear error where the process may not, and nothing changed
when it is 0."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.realtime import scheduling_of, set_fifo_priority

# setpriv (util-linux) drops CAP_SYS_NICE for the command it execs; the rtprio limit stays 0
NO_SYS_NICE = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", "--"]


def fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


needs_fifo = pytest.mark.skipif(not fifo_permitted(),
                                reason="this user may not use SCHED_FIFO (no CAP_SYS_NICE)")


def sleeper(code: str, prefix: list[str] | None = None) -> subprocess.Popen:
    """A Python child with a second thread that runs ``code`` and says 'ready'."""
    script = ("import threading, time\n"
              "threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
              f"{code}\nprint('ready', flush=True)\ntime.sleep(30)\n")
    proc = subprocess.Popen([*(prefix or []), sys.executable, "-c", script],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "ready", line + proc.stdout.read()
    return proc


@needs_fifo
def test_every_thread_of_the_process_is_set():
    proc = sleeper("from cdpr_ros.realtime import set_fifo_priority\n"
                   "assert set_fifo_priority(7) == 2")
    try:
        assert scheduling_of(proc.pid) == {("SCHED_FIFO", 7)}
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("priority", [0, -1, 100])
def test_a_priority_out_of_range_is_refused(priority):
    with pytest.raises(ValueError, match=f"1 to 99, got {priority}"):
        set_fifo_priority(priority)


def test_without_the_capability_the_error_says_what_is_needed():
    code = ("from cdpr_ros.realtime import set_fifo_priority\n"
            "try:\n    set_fifo_priority(50)\n"
            "except PermissionError as exc:\n    print(exc)\n    raise SystemExit(3)\n")
    result = subprocess.run([*NO_SYS_NICE, sys.executable, "-c", code], capture_output=True,
                            text=True)
    assert result.returncode == 3, result.stdout + result.stderr
    assert "SCHED_FIFO priority 50 not permitted" in result.stdout
    assert "CAP_SYS_NICE or an rtprio limit" in result.stdout


def node_scheduling(graph, tmp_path, prefix=(), **params) -> tuple[NodeProcess, set]:
    sim = graph.add(NodeProcess("sim_node", env=graph.env, log_dir=tmp_path,
                                params={"marker_rate": 0.0, **params}, prefix=prefix))
    assert sim.log_path is not None
    wait_until(lambda: "cdpr4: 4 cables" in sim.log_path.read_text(), 30, "sim_node up", graph)
    time.sleep(0.5)  # the executor's threads start after the node is built
    assert sim.proc is not None
    return sim, scheduling_of(sim.proc.pid)


@pytest.mark.ros
@needs_fifo
def test_a_node_runs_every_thread_under_its_thread_priority(graph, tmp_path):
    sim, found = node_scheduling(graph, tmp_path, thread_priority=20)
    assert found == {("SCHED_FIFO", 20)}, found
    assert sim.log_path is not None
    assert "SCHED_FIFO priority 20 on" in sim.log_path.read_text()


@pytest.mark.ros
def test_priority_0_leaves_the_node_on_the_normal_scheduler(graph, tmp_path):
    _, found = node_scheduling(graph, tmp_path)
    assert found == {("SCHED_OTHER", 0)}, found


@pytest.mark.ros
def test_a_node_that_may_not_warns_and_runs(graph, tmp_path):
    sim, found = node_scheduling(graph, tmp_path, prefix=NO_SYS_NICE, thread_priority=50)
    assert found == {("SCHED_OTHER", 0)}, found
    assert sim.running
    assert sim.log_path is not None
    log = sim.log_path.read_text()
    assert "thread_priority 50: SCHED_FIFO priority 50 not permitted" in log
    assert "running on the normal scheduler" in log
