"""Progress of the long commands (cdpr_ros.progress): real commands, cheapest options.

Off a terminal (a pipe, as in CI) a command prints one plain line per stage, naming the stage,
how far it and the whole are and an ETA, then one final line, and nothing else until its
results; on a pseudo-terminal it draws rich's live display. ``cdpr-eval table`` prints its
tables only after the progress.
"""

from __future__ import annotations

import io
import os
import pty
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cdpr_ros.progress import Progress, Stage

STAGE_LINE = re.compile(
    r"^\[(?P<k>\d+)/(?P<n>\d+)\] (?P<stage>.+?): (?P<done>[\d.]+)/(?P<total>[\d.]+) "
    r"(?P<unit>\w+) in \d+:\d\d:\d\d(?P<rest>.*); all (?P<pct>\d+) % in \d+:\d\d:\d\d, "
    r"ETA \d+:\d\d:\d\d$")
CLEAN_ENV = ("FORCE_COLOR", "TTY_COMPATIBLE", "NO_COLOR", "COLUMNS")


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in CLEAN_ENV}


def _eval(tmp_path: Path, *args: str) -> list[str]:
    """``cdpr-eval ARGS`` with stdout a pipe; its stdout lines (it must succeed)."""
    out = subprocess.run([sys.executable, "-m", "cdpr_ros.cli.eval", *args], cwd=tmp_path,
                         env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "\r" not in out.stdout and "\x1b" not in out.stdout, "live display off a terminal"
    return out.stdout.splitlines()


def _progress(lines: list[str], title: str, stages: list[str]) -> tuple[list[dict], int]:
    """The stage lines (each parsed) and the index of the final line; every line before the
    final one is a stage line, one per stage, in order, each complete."""
    final = next((i for i, line in enumerate(lines)
                  if re.fullmatch(rf"{re.escape(title)}: \d+ of \d+ stages done in "
                                  r"\d+:\d\d:\d\d", line)), None)
    assert final is not None, f"no final line of {title!r} in {lines[:6]}"
    parsed = []
    for line in lines[:final]:
        match = STAGE_LINE.match(line)
        assert match, f"not a stage line before {title!r}'s final line: {line!r}"
        parsed.append(match.groupdict())
    assert [p["stage"] for p in parsed] == stages
    assert [(int(p["k"]), int(p["n"])) for p in parsed] == [
        (k, len(stages)) for k in range(1, len(stages) + 1)]
    for p in parsed:  # the plan matched the work: the stage ended at its total
        assert p["done"] == p["total"], p
    assert parsed[-1]["pct"] == "100"
    assert lines[final] == f"{title}: {len(stages)} of {len(stages)} stages done in " \
        + lines[final].rsplit(" in ", 1)[1]
    return parsed, final


def test_table_prints_a_line_per_stage_and_its_tables_at_the_end(tmp_path):
    lines = _eval(tmp_path, "table", "--controllers", "pid", "--trajectories", "circle",
                  "--no-plots", "--out", str(tmp_path))
    parsed, final = _progress(lines, "cdpr-eval table", ["waypoint", "timed"])
    assert [(p["done"], p["unit"]) for p in parsed] == [("1", "runs"), ("1", "runs")]
    rest = lines[final + 1:]
    titles = [line for line in rest if line.startswith("# ")]
    assert titles == ["# waypoint protocol, dt = 0.1 s, fine physics",
                      "# timed protocol, dt = 0.1 s, fine physics"]
    assert sum(line.startswith("| pid | circle |") for line in rest) == 2
    assert not any(line.startswith("|") for line in lines[:final])


def test_tune_prints_a_line_per_period_with_its_gains(tmp_path):
    gains = tmp_path / "gains.yaml"
    lines = _eval(tmp_path, "tune", "--dt", "0.1", "0.2", "--evals", "3", "--out", str(gains))
    parsed, final = _progress(lines, "cdpr-eval tune", ["pid dt=0.1 s", "pid dt=0.2 s"])
    for p in parsed:
        assert p["unit"] == "evaluations" and 0 < float(p["done"]) <= 3
        assert re.fullmatch(r"; kp=[\d.]+ ki=[\d.]+ kd=[\d.]+ \(tuning cost [\d.]+ m\)",
                            p["rest"]), p["rest"]
    assert lines[final + 1:] == [f"wrote {gains}"]
    assert gains.is_file()


def test_a_terminal_gets_the_live_display(tmp_path):
    """On a pseudo-terminal: rich's live display (cursor hidden, bars redrawn in place), the
    stage line still printed above it."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: cdpr-eval paper on the pty
        try:
            os.chdir(tmp_path)
            os.execve(sys.executable, [sys.executable, "-m", "cdpr_ros.cli.eval", "paper",
                                       "--controllers", "pid", "--out", str(tmp_path)],
                      {**_env(), "TERM": "xterm-256color", "COLUMNS": "120"})
        finally:
            os._exit(127)
    chunks = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            data = os.read(fd, 65536)
        except OSError:  # the child closed the pty
            break
        if not data:
            break
        chunks.append(data)
    os.close(fd)
    _, status = os.waitpid(pid, 0)
    text = b"".join(chunks).decode("utf-8", "replace")
    assert os.waitstatus_to_exitcode(status) == 0, text[-2000:]
    assert "\x1b[?25l" in text and "\x1b[?25h" in text, "no live display: " + text[:500]
    assert "━" in text and "\x1b[2K" in text  # rich's bars, lines redrawn in place
    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text).replace("\r", "\n")
    stages = [m.groupdict() for line in plain.splitlines() if (m := STAGE_LINE.match(line))]
    assert [(p["stage"], p["done"], p["total"]) for p in stages] == [("paper", "3", "3")], \
        plain[-1500:]
    assert "# Table 1: waypoint protocol" in plain


def test_a_stage_stopped_by_an_error_says_so_and_the_error_propagates():
    out = io.StringIO()
    with pytest.raises(RuntimeError, match="diverged"):
        with Progress("job", [Stage("first", 2), Stage("second", 1, "s")], file=out) as bar:
            bar.switch("first")
            bar.advance()
            bar.advance()
            bar.switch("second")
            raise RuntimeError("diverged")
    lines = out.getvalue().splitlines()
    assert len(lines) == 2
    assert STAGE_LINE.match(lines[0])["stage"] == "first"
    assert lines[1].startswith("[2/2] second: 0/1 s in ") and "stopped" in lines[1]
    with pytest.raises(ValueError, match="no planned stage 'third'"):
        with Progress("job", [Stage("first", 1)], file=io.StringIO()) as bar:
            bar.switch("third")
