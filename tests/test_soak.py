"""The soak benchmark's 20 s version (``bench/soak.py``, run as it is: ``make soak`` runs it for
10 minutes): sim_node, pid_controller at 500 Hz, trajectory_publisher and bag_recorder as real
processes over real DDS (isolated domain).

Asserted as in the soak: no command lost or repeated between the controller and the sim (the
sim's own count from the controller's sequence numbers, every command counted), the recorder
got every command the controller counted, and no node's RSS grows by 5 % or more. The rates
are the soak's figures, not this test's: they measure the machine (a fresh-clone CI run here
reached 89 % of the states and 85 % of the commands of 500 Hz under SCHED_FIFO with nothing
else running, its four nodes using 1.86 of the 2 cores, 2.5 times the CPU per message of the
10-minute soak in results/soak.json), so the test records them and asserts only that the loop
ran (:data:`LOOP_RUNS_FRACTION`); the 99.5 % target is ``make soak``'s (results/soak.json).
"""

from __future__ import annotations

import json

import pytest
from _figures import record

from bench.soak import PRIORITIES, TARGETS, run_soak
from bench.soak_figures import summary_lines

pytestmark = pytest.mark.ros
DURATION_S = 20.0
LOOP_RUNS_FRACTION = 0.1
"""A loop that stalls or stops sends almost nothing; one that runs, however slow the machine,
sends a good part of its periods (52 % of 500 Hz on the slowest run measured here): a tenth
tells the two apart without measuring the machine."""


def test_soak_20s_loses_no_command_and_keeps_memory(ros_env, tmp_path):
    result = run_soak(DURATION_S, env=ros_env, workdir=tmp_path, warmup=5.0)
    (tmp_path / "soak.json").write_text(json.dumps(result, indent=2))
    print("\n".join(summary_lines(result)))
    commands = result["commands"]
    assert commands["sent"] > LOOP_RUNS_FRACTION * result["nominal_rate_hz"] * DURATION_S
    assert commands["lost"] == 0 and commands["duplicated"] == 0, commands
    assert commands["uncounted"] == 0 and commands["counted"] == commands["received"], commands
    assert result["targets"]["lost_commands_0"]["pass"], commands
    assert result["targets"]["recorder_lost_0"]["pass"], commands
    for name, rss in result["rss"].items():
        assert rss["growth"] < TARGETS["rss_growth"], (name, rss)
    assert result["state_stream"]["fraction"] >= LOOP_RUNS_FRACTION, result["state_stream"]
    assert result["command_stream"]["fraction"] >= LOOP_RUNS_FRACTION, result["command_stream"]
    assert result["duration_s"] == pytest.approx(DURATION_S, abs=1.0)
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    for name, value in [("commands_sent", commands["sent"]), ("commands_lost", commands["lost"]),
                        ("commands_duplicated", commands["duplicated"]),
                        ("state_rate_share", result["state_stream"]["fraction"]),
                        ("command_rate_share", result["command_stream"]["fraction"]),
                        ("rss_growth_max", max(r["growth"] for r in result["rss"].values()))]:
        record(name, value)
    assert result["graph"]["thread_priority"] == PRIORITIES
