"""``make demo``'s program end to end: a short run, its report, and a clean Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def processes_tagged(tag: str) -> list[int]:
    """PIDs whose environment holds CDPR_TEST_TAG=tag (the demo's children inherit it)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if f"CDPR_TEST_TAG={tag}".encode() in (proc / "environ").read_bytes():
                found.append(int(proc.name))
        except OSError:
            continue
    return found


def start_demo(tmp_path, ros_env, duration: float):
    tag = uuid.uuid4().hex
    env = dict(ros_env, CDPR_TEST_TAG=tag)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cdpr_ros.cli.demo", "--duration", str(duration), "--out",
         str(tmp_path / "run")], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return proc, tag


def test_demo_runs_and_reports(tmp_path, ros_env):
    proc, tag = start_demo(tmp_path, ros_env, 40.0)
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    segments = summary["segments"]
    assert [(s["controller"], s["trajectory"]) for s in segments] == [
        ("pid", "circle"), ("ppo_track", "circle"), ("pid", "spiral2")]
    for seg in segments:
        assert seg["control_rate_hz"] == 10.0
        assert seg["commands"] > 0 and seg["gaps"] == 0
        assert seg["sources"] == [seg["controller"]], out  # only the active controller drove it
    assert segments[0]["rms_m"] < 0.005  # PID tracks the circle within millimetres
    assert segments[1]["rms_m"] < 0.01  # and so does the tracking policy
    assert summary["sim_node"]["rejected"] == "0"
    assert (tmp_path / "run" / "tracking.png").stat().st_size > 20_000
    assert "| pid " in out and "gaps" in out
    assert processes_tagged(tag) == []
    check_bag(tmp_path / "run", summary, out)


def check_bag(run: Path, summary: dict, out: str) -> None:
    """The demo's recording: a complete rosbags-readable MCAP bag of the whole run."""
    import yaml
    from rosbags.rosbag2 import Reader

    bag = run / "bag"
    assert summary["bag"] == str(bag) and f"bag: {bag}" in out
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    with Reader(bag) as reader:
        counts = {topic: info.msgcount for topic, info in reader.topics.items()}
        stored = sum(1 for _ in reader.messages())
    assert not (bag / ".active").exists()  # every split closed
    assert set(counts) == {"/cdpr/state", "/cdpr/cable_forces", "/cdpr/setpoint",
                           "/cdpr/active_controller", "/cdpr/pid/cable_forces",
                           "/cdpr/ppo_track/cable_forces"}
    assert stored == sum(counts.values())
    assert counts["/cdpr/state"] > 1000  # 100 Hz over the run
    # every command of the scored segments, and those of the moves and the set-up
    assert counts["/cdpr/cable_forces"] >= sum(s["commands"] for s in summary["segments"])
    assert counts["/cdpr/active_controller"] >= 3  # pid -> ppo_track -> pid


def test_demo_ctrl_c_leaves_nothing_running(tmp_path, ros_env):
    proc, tag = start_demo(tmp_path, ros_env, 60.0)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if len(processes_tagged(tag)) >= 7:  # the demo, its five nodes and the recorder
            break
        time.sleep(0.2)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "interrupted" in out
    time.sleep(0.5)
    assert processes_tagged(tag) == []
    assert os.path.isdir(tmp_path / "run" / "logs")
