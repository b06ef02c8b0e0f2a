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
        [sys.executable, "-m", "cdpr_ros.demo", "--duration", str(duration), "--out",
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
        ("pid", "circle"), ("trpo", "circle"), ("pid", "spiral2")]
    for seg in segments:
        assert seg["control_rate_hz"] == 10.0
        assert seg["commands"] > 0 and seg["gaps"] == 0
        assert seg["sources"] == [seg["controller"]], out  # only the active controller drove it
    assert segments[0]["rms_m"] < 0.005  # PID tracks the circle within millimetres
    assert summary["sim_node"]["rejected"] == "0"
    assert (tmp_path / "run" / "tracking.png").stat().st_size > 20_000
    assert "| pid " in out and "gaps" in out
    assert processes_tagged(tag) == []


def test_demo_ctrl_c_leaves_nothing_running(tmp_path, ros_env):
    proc, tag = start_demo(tmp_path, ros_env, 60.0)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if len(processes_tagged(tag)) >= 6:  # the demo and its five nodes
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
