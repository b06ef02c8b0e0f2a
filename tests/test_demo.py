"""``make demo``'s program end to end: a short run, its report, and a clean Ctrl-C."""

from __future__ import annotations

import json
import os
import re
import signal
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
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


def start_demo(out: Path, env: dict[str, str], duration: float, robot: str = "sim"):
    tag = uuid.uuid4().hex
    env = dict(env, CDPR_TEST_TAG=tag)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cdpr_ros.cli.demo", "--duration", str(duration), "--out",
         str(out), "--robot", robot, "--foxglove-port", "0"], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return proc, tag


def run_demo(out: Path, env: dict[str, str], duration: float, robot: str = "sim"):
    """A whole demo run: (its output, summary.json, tag); asserts it exited 0."""
    proc, tag = start_demo(out, env, duration, robot)
    text, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0, text
    return text, json.loads((out / "summary.json").read_text()), tag


@pytest.fixture(scope="module")
def sim_demo(tmp_path_factory, _ros_isolation):
    """One 40 s demo on the simulated robot (sim_node), shared by the tests that read it."""
    out = tmp_path_factory.mktemp("sim_demo") / "run"
    text, summary, tag = run_demo(out, dict(os.environ, **_ros_isolation), 40.0)
    return out, text, summary, tag


DEMO_RMS_M = 0.01
"""Each segment's timed RMS at 10 Hz, on either robot side. Offline (no latency) the segments
score 0.61 / 0.63 / 0.92 mm (PID circle, ppo_residual circle, PID spiral 2 at the demo's
periods). Real time adds lateness: the robot counts a gap only when commands arrive more than
1.5 periods apart, so a run without gaps may still have commands up to ~50 ms late, and
offline with every command U(0, 50 ms) late the segments score 2.7-6.2 / 3.7-10.8 /
2.5-4.6 mm (seeds 0-2). Measured, 3 runs under load (load average 10-30 on 2 cores): sim
0.69-1.37 / 0.53-7.26 / 1.38-5.06 mm, servo 0.83-3.07 / 0.53-0.56 / 1.40-6.17 mm (7.26 mm with
no gap: late commands, as above; 6.17 mm with 7 gaps). 10 mm: the late-command bound; a tighter
one fails a correct demo on a loaded machine (the 5 mm before it failed a CI run: 5.4 mm)."""


def check_segments(summary: dict, out: str) -> None:
    segments = summary["segments"]
    for seg in segments:
        print(f"{summary['robot_side']}: {seg['controller']} {seg['trajectory']} "
              f"RMS {seg['rms_m'] * 1e3:.3f} mm, {seg['gaps']} gaps")
    assert [(s["controller"], s["trajectory"]) for s in segments] == [
        ("pid", "circle"), ("ppo_residual", "circle"), ("pid", "spiral2")]
    for seg in segments:
        assert seg["control_rate_hz"] == 10.0
        # at most one gap: a 2-core CI machine starved the robot side once (1 gap in 97), and
        # so did this one once in 3 runs at load average 11 (7 gaps once at load 30)
        assert seg["commands"] > 0 and seg["gaps"] <= 1
        assert seg["sources"] == [seg["controller"]], out  # only the active controller drove it
        assert seg["rms_m"] < DEMO_RMS_M, seg
    robot = summary["robot"]
    invalid = {k: v for k, v in robot.items()
               if k.startswith("rejected_") and k != "rejected_stale" and v != "0"}
    assert not invalid, invalid  # no command was malformed, out of range or mis-stamped
    # a command past its freshness window at most once: a CI run on 2 cores starved the PID
    # once on the servo side (1 stale of 458), as it starves the one gap allowed above
    assert int(robot["rejected_stale"]) <= 1, robot
    assert robot["rejected"] == robot["rejected_stale"], robot


def test_demo_runs_and_reports(sim_demo):
    run, out, summary, tag = sim_demo
    check_segments(summary, out)
    assert summary["robot_side"] == "sim"
    assert (run / "tracking.png").stat().st_size > 20_000
    assert "| pid " in out and "gaps" in out
    assert re.search(r"live view: open https://app\.foxglove\.dev/\?ds=foxglove-websocket&"
                     r"ds\.url=ws://127\.0\.0\.1:\d+ ", out), out
    assert processes_tagged(tag) == []
    check_bag(run, summary, out)


SERVO_TOLERANCE_M = 0.002
"""The servo side (servo_driver over the simulated bus, 12-bit encoders, + state_estimator)
tracks like the sim_node graph: the median over the three segments of |servo RMS - sim RMS|
is within this. What the servo side itself adds (the estimate from quantised lengths, the
filtered velocity, one more DDS hop) was 0.02-0.24 mm on the segments that neither run had
starved, and a servo side that is off is off on every segment. Load (late commands, see
DEMO_RMS_M) moves single segments of either run by millimetres: measured, 3 runs at load
average 10-30, per segment 0.02-6.70 mm apart, the median 0.12, 1.70 and 0.24 mm (1.70: two
segments starved in one run); CI once 2.7 mm on one segment. 2 mm, as before that CI run,
on the median instead of on every segment and without a second run."""


def servo_apart(sim: dict, servo: dict) -> tuple[float, list[str]]:
    """The median over the segments of |servo RMS - sim RMS| (m), and a line per segment."""
    lines, diffs = [], []
    for s, v in zip(sim["segments"], servo["segments"], strict=True):
        diffs.append(abs(v["rms_m"] - s["rms_m"]))
        lines.append(f"{s['controller']} {s['trajectory']}: sim {s['rms_m'] * 1e3:.2f} mm, "
                     f"servo {v['rms_m'] * 1e3:.2f} mm")
    return float(np.median(diffs)), lines


def test_servo_apart_takes_the_median():
    def summary(*rms: float) -> dict:
        return {"segments": [{"controller": "pid", "trajectory": "circle", "rms_m": r}
                             for r in rms]}

    sim = summary(0.0007, 0.0005, 0.0014)
    assert servo_apart(sim, summary(0.0009, 0.0072, 0.0015))[0] == pytest.approx(0.0002)
    assert servo_apart(sim, summary(0.0037, 0.0035, 0.0044))[0] > SERVO_TOLERANCE_M  # all off


def test_servo_side_tracks_like_the_sim(sim_demo, tmp_path, ros_env):
    """Same controllers, same configs (demo.yaml): only the robot side differs."""
    _, _, sim, _ = sim_demo
    out, servo, tag = run_demo(tmp_path / "run", ros_env, 40.0, "servo")
    median, lines = servo_apart(sim, servo)
    print("\n".join(lines) + f"\nmedian {median * 1e3:.2f} mm apart")
    check_segments(servo, out)
    assert servo["robot_side"] == "servo"
    assert processes_tagged(tag) == []
    assert median <= SERVO_TOLERANCE_M, lines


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
    assert set(counts) == {"/cdpr/state", "/cdpr/odometry", "/cdpr/cable_forces",
                           "/cdpr/setpoint", "/cdpr/active_controller", "/cdpr/pid/cable_forces",
                           "/cdpr/ppo_residual/cable_forces"}
    assert stored == sum(counts.values())
    splits = sorted(bag.glob("*.mcap"))
    assert len(splits) >= 3, splits  # 10 s splits
    for split in splits:  # repeat_transient_local: each split has the latched topics
        with Reader(split) as reader:
            latched = {t for t, info in reader.topics.items() if info.msgcount}
        assert {"/cdpr/setpoint", "/cdpr/active_controller"} <= latched, (split.name, latched)
    assert counts["/cdpr/state"] > 1000  # 100 Hz over the run
    # one odometry beside each state, with its stamp, from the first the recorder heard on
    stamps = {"/cdpr/state": [], "/cdpr/odometry": []}
    with Reader(bag) as reader:
        chosen = [c for c in reader.connections if c.topic in stamps]
        for connection, _, raw in reader.messages(connections=chosen):
            assert raw[1] == 1  # CDR little endian: the header's stamp follows at 4
            stamps[connection.topic].append(struct.unpack_from("<iI", raw, 4))
    odom, state = stamps["/cdpr/odometry"], stamps["/cdpr/state"]
    # the recorder matched the two publishers at different moments, and a stop may fall
    # between a state and its odometry: compare where both were being recorded
    lo, hi = max(min(odom), min(state)), min(max(odom), max(state))
    both = {s for s in state if lo <= s <= hi}
    assert both == {o for o in odom if lo <= o <= hi} and len(both) > 0.9 * len(state)
    # every command of the scored segments, and those of the moves and the set-up
    assert counts["/cdpr/cable_forces"] >= sum(s["commands"] for s in summary["segments"])
    assert counts["/cdpr/active_controller"] >= 3  # pid -> ppo_residual -> pid


def test_demo_ctrl_c_leaves_nothing_running(tmp_path, ros_env):
    proc, tag = start_demo(tmp_path / "run", ros_env, 60.0)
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
