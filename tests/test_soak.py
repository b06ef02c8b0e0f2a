"""The soak benchmark's 20 s version (``bench/soak.py``, run as it is: ``make soak`` runs it for
10 minutes): sim_node, pid_controller at 500 Hz, trajectory_publisher and bag_recorder as real
processes over real DDS (isolated domain).

Asserted as in the soak: no command lost or repeated between the controller and the sim (the
sim's own count from the controller's sequence numbers, every command counted), the recorder
got every command the controller counted, and no node's RSS grows by 5 % or more. The nodes
run at the soak's thread_priority (SCHED_FIFO) where the process may; the rates are asserted
only at RATE_FRACTION of nominal, a guard that the loop runs: on the normal scheduler beside
other test runs the 500 Hz graph achieves what CPU it gets (measured here: states 73 to 98 %,
commands 42 to 92 % of 500 Hz). The 99.5 % target is the soak's (``make soak``,
results/soak.json).
"""

from __future__ import annotations

import json

import pytest

from bench.soak import PRIORITIES, TARGETS, run_soak, summary_lines

pytestmark = pytest.mark.ros
DURATION_S = 20.0
RATE_FRACTION = 0.4


def test_soak_20s_loses_no_command_and_keeps_memory(ros_env, tmp_path):
    result = run_soak(DURATION_S, env=ros_env, workdir=tmp_path, warmup=5.0)
    (tmp_path / "soak.json").write_text(json.dumps(result, indent=2))
    print("\n".join(summary_lines(result)))
    commands = result["commands"]
    assert commands["sent"] > RATE_FRACTION * result["nominal_rate_hz"] * DURATION_S
    assert commands["lost"] == 0 and commands["duplicated"] == 0, commands
    assert commands["uncounted"] == 0 and commands["counted"] == commands["received"], commands
    assert result["targets"]["lost_commands_0"]["pass"], commands
    assert result["targets"]["recorder_lost_0"]["pass"], commands
    for name, rss in result["rss"].items():
        assert rss["growth"] < TARGETS["rss_growth"], (name, rss)
    assert result["state_stream"]["fraction"] >= RATE_FRACTION, result["state_stream"]
    assert result["command_stream"]["fraction"] >= RATE_FRACTION, result["command_stream"]
    assert result["duration_s"] == pytest.approx(DURATION_S, abs=1.0)
    assert all(code == 0 for code in result["exit_codes"].values()), result["exit_codes"]
    assert result["graph"]["thread_priority"] == PRIORITIES
