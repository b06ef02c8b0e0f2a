"""The soak benchmark's 20 s version (``bench/soak.py``, run as it is: ``make soak`` runs it for
10 minutes): sim_node, pid_controller at 500 Hz, trajectory_publisher and bag_recorder as real
processes over real DDS (isolated domain).

Asserted as in the soak: no command lost or repeated between the controller and the sim (the
sim's own count from the controller's sequence numbers, every command counted), the recorder
got every command the controller counted, and no node's RSS grows by 5 % or more. The nodes
run at the soak's thread_priority (SCHED_FIFO) where the process may, and the rates are
asserted at the fraction of nominal that the scheduler they got allows (:func:`rate_fraction`).
The 99.5 % target is the soak's, over 10 minutes (``make soak``, results/soak.json).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from _figures import record

from bench.soak import PRIORITIES, TARGETS, run_soak
from bench.soak_figures import summary_lines

pytestmark = pytest.mark.ros
DURATION_S = 20.0
FIFO_RATE_FRACTION = 0.98
"""Under SCHED_FIFO the graph runs before every normal process (a CPU hog beside it included):
what it misses is its own four processes contending for 2 cores. Measured, 3 runs at load
average 5-7 on 2 cores: states 99.25-99.91 %, commands 99.16-99.90 % of 500 Hz (6 to 77 gaps,
at most 84 of the 10 000 periods missed, intervals up to 11.3 ms). 98 % admits 200 missed
periods, 2.4 times the worst run; a graph whose loop falls behind misses thousands."""
NORMAL_RATE_FRACTION = 0.4
"""On the normal scheduler (a machine that refuses SCHED_FIFO) the graph gets what CPU the
other processes leave it: measured states 73 to 98 %, commands 42 to 92 % of 500 Hz beside
other test runs (97.3-98.1 % once at load average 2); 40 % only guards that the loop runs."""


def rate_fraction() -> float:
    """The rate fraction to assert: FIFO_RATE_FRACTION where a process may take the graph's
    highest SCHED_FIFO priority (as the nodes do), else NORMAL_RATE_FRACTION."""
    probe = subprocess.run(
        [sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
         f"os.sched_param({max(PRIORITIES.values())}))"], capture_output=True, check=False)
    return FIFO_RATE_FRACTION if probe.returncode == 0 else NORMAL_RATE_FRACTION


def test_soak_20s_loses_no_command_and_keeps_memory(ros_env, tmp_path):
    result = run_soak(DURATION_S, env=ros_env, workdir=tmp_path, warmup=5.0)
    (tmp_path / "soak.json").write_text(json.dumps(result, indent=2))
    print("\n".join(summary_lines(result)))
    commands = result["commands"]
    fraction = rate_fraction()
    print(f"rates asserted at {fraction:.0%} of nominal")
    assert commands["sent"] > fraction * result["nominal_rate_hz"] * DURATION_S
    assert commands["lost"] == 0 and commands["duplicated"] == 0, commands
    assert commands["uncounted"] == 0 and commands["counted"] == commands["received"], commands
    assert result["targets"]["lost_commands_0"]["pass"], commands
    assert result["targets"]["recorder_lost_0"]["pass"], commands
    for name, rss in result["rss"].items():
        assert rss["growth"] < TARGETS["rss_growth"], (name, rss)
    assert result["state_stream"]["fraction"] >= fraction, result["state_stream"]
    assert result["command_stream"]["fraction"] >= fraction, result["command_stream"]
    assert result["duration_s"] == pytest.approx(DURATION_S, abs=1.0)
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    for name, value in [("commands_sent", commands["sent"]), ("commands_lost", commands["lost"]),
                        ("commands_duplicated", commands["duplicated"]),
                        ("state_rate_share", result["state_stream"]["fraction"]),
                        ("command_rate_share", result["command_stream"]["fraction"]),
                        ("rss_growth_max", max(r["growth"] for r in result["rss"].values()))]:
        record(name, value)
    assert result["graph"]["thread_priority"] == PRIORITIES
