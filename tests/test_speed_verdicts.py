"""The Speed page's verdicts are computed (issue #23): every "met / not met" from the results
files against bench/targets.py's targets, no fallback for a missing key, and the page holds what
``python -m tools.speed_readme`` writes from results/ today.

Planted data: a copy of results/ in a temp dir with one figure changed (a slower median, a
faster arbiter, a key removed)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from bench.targets import TARGETS, ResultsKeyError, Target, lookup, measure, met
from tools import speed_readme

RESULTS = speed_readme.RESULTS


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    """A copy of the results files the section reads."""
    for name in speed_readme.FILES + ("bench.md", "loop.md", "loop_100hz.md",
                                      "training_speed.md", "recorder.md"):
        shutil.copy(RESULTS / name, tmp_path / name)
    return tmp_path


def edit(folder: Path, file: str, change: Any) -> None:
    """Rewrite ``folder/file``'s JSON through ``change(data)``."""
    data = json.loads((folder / file).read_text())
    change(data)
    (folder / file).write_text(json.dumps(data))


def loop_100hz_hops(folder: Path, arbiter: float, events: float) -> None:
    """Plant the two 100 Hz ratios over bare that the section reads from loop.json."""
    def change(data: dict) -> None:
        product = next(r for r in data["rates"] if r["rate_hz"] == 100.0)["product"]
        product["pid/timer/events+arbiter"]["over_bare_p50"] = arbiter
        product["pid/timer/events"]["over_bare_p50"] = events
    edit(folder, "loop.json", change)


def set_measurement(data: Any, target: Target, value: float) -> None:
    """Set what ``target`` measures in ``data`` to ``value`` (every item, with a reduce)."""
    if target.reduce is None:
        parent = lookup(data, target.path[:-1], target.file)
        parent[target.path[-1]] = value
        return
    items = lookup(data, target.path, target.file)
    for item in (items.values() if isinstance(items, dict) else items):
        parent = lookup(item, target.then[:-1], target.file)
        parent[target.then[-1]] = value
        for key, _op, x in target.where:  # make every item count
            lookup(item, key[:-1], target.file)[key[-1]] = x


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_every_target_flips_with_its_measurement(name: str) -> None:
    target = TARGETS[name]
    data = json.loads((RESULTS / target.file).read_text())
    better, worse = ((target.bound * 0.5, target.bound * 2.0) if target.op == "<="
                     else (target.bound * 2.0, target.bound * 0.5))
    set_measurement(data, target, better)
    assert met(target, measure(target, data)), (name, better)
    set_measurement(data, target, worse)
    assert not met(target, measure(target, data)), (name, worse)


def test_a_slower_pid_median_prints_not_met(planted: Path) -> None:
    loop_100hz_hops(planted, 2.5, 2.0)
    bound = TARGETS["pid_p50"].bound

    def within(data: dict) -> None:  # the shipped median met it on a fast day only
        next(r for r in data["controllers"] if r["controller"] == "pid")["p50_us"] = 0.5 * bound
    edit(planted, "bench.json", within)
    text = speed_readme.section(planted)
    assert f"(target {TARGETS['pid_p50'].text()}: met)" in text

    def slower(data: dict) -> None:
        next(r for r in data["controllers"] if r["controller"] == "pid")["p50_us"] = 1.5 * bound
    edit(planted, "bench.json", slower)
    text = speed_readme.section(planted)
    assert f"PID: {1.5 * bound:.1f} µs at p50 (target {TARGETS['pid_p50'].text()}: " \
        "**not met**)" in text


def test_a_faster_100hz_loop_prints_met(planted: Path) -> None:
    loop_100hz_hops(planted, 2.5, 2.0)
    assert "(target ≤ x1.2 at both: **not met**)" in speed_readme.section(planted)

    def faster(data: dict) -> None:
        run = data["rates"][0]["product"]["pid/timer/events+composed"]
        run["over_bare_p50"] = run["over_bare_p99"] = 1.1
        run["p99_ms"] = 1.0
    edit(planted, "loop_100hz.json", faster)
    text = speed_readme.section(planted)
    assert "(target ≤ x1.2 at both: met)" in text
    assert "The absolute p99 target (≤ 1.5 ms) is met: 1.00 ms" in text


def test_comparison_words_follow_the_data(planted: Path) -> None:
    loop_100hz_hops(planted, 2.5, 2.0)
    assert "x2.50 at 100 Hz, above x2.00 without it" in speed_readme.section(planted)
    loop_100hz_hops(planted, 1.5, 2.0)
    assert "x1.50 at 100 Hz, below x2.00 without it" in speed_readme.section(planted)


@pytest.mark.parametrize("file, path", [
    ("loop_100hz.json", ("rates", 0, "product", "pid/timer/events+composed", "over_bare_p99")),
    ("bench.json", ("controllers", 0, "p50_us")),
    ("recorder.json", ("rates", 0, "lost")),
])
def test_a_missing_key_is_an_error_naming_file_and_key(planted: Path, file: str,
                                                       path: tuple) -> None:
    loop_100hz_hops(planted, 2.5, 2.0)
    speed_readme.section(planted)  # complete: no error

    def drop(data: Any) -> None:
        for step in path[:-1]:
            data = data[step]
        del data[path[-1]]
    edit(planted, file, drop)
    with pytest.raises(ResultsKeyError) as err:
        speed_readme.section(planted)
    assert f"results/{file}" in str(err.value) and path[-1] in str(err.value), str(err.value)


def test_the_page_holds_the_section_written_from_results() -> None:
    """Red while a results file lacks a key the section needs (a stale file: regenerate it) or
    the page was not rewritten after the files changed (``python -m tools.speed_readme``)."""
    text = speed_readme.TARGET.read_text()
    expected = speed_readme.replace_section(text, speed_readme.section())
    assert text == expected, f"{speed_readme.TARGET}: run python -m tools.speed_readme"
