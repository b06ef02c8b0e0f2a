"""LoopStats and its level rule on synthetic cycle times (deterministic, no ROS)."""

from __future__ import annotations

import pytest

from cdpr_ros.control.loop_stats import LoopStats, loop_level
from cdpr_ros.safety.status import Level

PERIOD = 0.1


def run(stats: LoopStats, starts, compute: float = 0.001) -> None:
    for t in starts:
        stats.record(t, compute)


def test_steady_loop_is_ok_at_its_rate():
    stats = LoopStats(PERIOD, window=2.0)
    run(stats, [100.0 + i * PERIOD for i in range(50)])
    report = stats.report(100.0 + 49 * PERIOD + 0.05)  # between two cycles
    assert report.achieved_rate == pytest.approx(10.0)
    assert report.nominal_rate == pytest.approx(10.0)
    assert report.cycles == 50 and report.recent_cycles == 20
    assert (report.missed_periods, report.recent_missed_periods) == (0, 0)
    assert report.compute_p50 == report.compute_p99 == report.compute_max == 0.001
    assert report.last_cycle_age == pytest.approx(0.05)
    assert loop_level(report) == (Level.OK, "running at 10 Hz")


def test_compute_percentiles_and_the_compute_budget():
    stats = LoopStats(PERIOD, window=10.0)
    for i in range(100):  # 1..100 ms
        stats.record(i * PERIOD, (i + 1) * 1e-3)
    report = stats.report(99 * PERIOD)
    assert report.compute_p50 == pytest.approx(0.0505)
    assert report.compute_p99 == pytest.approx(0.09901)
    assert report.compute_max == pytest.approx(0.1)
    level, message = loop_level(report)
    assert level is Level.WARN and "compute time p99 99 ms is over 50% of the 100 ms" in message
    fast = LoopStats(PERIOD)
    run(fast, [i * PERIOD for i in range(30)], compute=0.049)
    assert loop_level(fast.report(2.9))[0] is Level.OK  # 49 % of the period


def test_missed_periods_cumulative_and_recent():
    stats = LoopStats(PERIOD, window=2.0)
    starts = [0.0, 0.1, 0.2, 0.34]  # 1.4 periods: late, not missed
    starts += [0.64]  # 3 periods: 2 missed
    starts += [0.64 + 0.16]  # 1.6 periods: 1 missed (round(1.6) - 1)
    run(stats, starts)
    assert stats.missed_periods == 3
    early = stats.report(0.85)
    assert early.recent_missed_periods == 3
    level, message = loop_level(early)
    assert level is Level.WARN and "3 missed periods within 2 s" in message
    run(stats, [0.8 + 0.1 * i for i in range(1, 40)])
    later = stats.report(0.8 + 3.9)  # the misses are over 2 s old now
    assert (later.missed_periods, later.recent_missed_periods) == (3, 0)
    assert loop_level(later)[0] is Level.OK  # not sticky


def test_slow_loop_warns_on_its_rate():
    stats = LoopStats(PERIOD, window=2.0)
    run(stats, [i * 0.14 for i in range(30)])  # 7.1 Hz, each 1.4 periods: no missed period
    report = stats.report(29 * 0.14)
    assert report.recent_missed_periods == 0
    assert report.achieved_rate == pytest.approx(1 / 0.14)
    level, message = loop_level(report)
    assert level is Level.WARN and "achieved rate 7.14 Hz is below 90% of 10 Hz" in message


def test_a_stopped_loop_falls_then_goes_stale():
    period = 0.125  # binary-exact times
    stats = LoopStats(period, window=2.0)
    run(stats, [i * period for i in range(32)])  # the last at 3.875 s
    assert loop_level(stats.report(3.875 + 0.18))[0] is Level.OK  # not yet 1.5 periods
    stopping = stats.report(3.875 + 0.25)  # overdue: the time since the last counts
    assert stopping.recent_cycles == 14
    assert stopping.achieved_rate == pytest.approx(13 / (4.125 - 2.25))
    assert loop_level(stopping)[0] is Level.WARN
    idle = stats.report(3.875 + 2.0)
    assert (idle.recent_cycles, idle.achieved_rate, idle.cycles) == (0, 0.0, 32)
    assert idle.last_cycle_age == pytest.approx(2.0)
    assert loop_level(idle) == (Level.STALE, "nothing computed within 2 s")
    assert loop_level(idle, idle_reason="no state for 2 s") == (
        Level.STALE, "nothing computed within 2 s (no state for 2 s)")
    empty = LoopStats(PERIOD).report(5.0)
    assert loop_level(empty)[0] is Level.STALE and empty.last_cycle_age is None


def test_caller_warnings_come_first_and_beat_stale():
    stats = LoopStats(PERIOD)
    text = "control period 0.02 s differs from the policy's trained 0.1 s"
    assert loop_level(stats.report(1.0), [text]) == (
        Level.WARN, text + "; nothing computed within 2 s")
    run(stats, [i * PERIOD for i in range(30)])
    assert loop_level(stats.report(2.9), [text]) == (Level.WARN, text)


def test_lockstep_counts_no_missed_periods_and_judges_no_rate():
    stats = LoopStats(PERIOD, window=2.0, count_missed=False)
    run(stats, [0.0, 0.5, 0.51, 0.52, 1.5, 1.6])  # driven by the sim: irregular in wall time
    report = stats.report(1.6)
    assert (report.missed_periods, report.recent_missed_periods) == (0, 0)
    assert report.achieved_rate == pytest.approx(5 / 1.6)  # wall-time cycles per second
    assert loop_level(report) == (Level.OK, "running at 3.12 Hz of wall time (lockstep)")


def test_a_new_period_starts_a_new_window():
    stats = LoopStats(PERIOD)
    run(stats, [i * PERIOD for i in range(30)])
    stats.set_period(0.02)
    run(stats, [3.5 + i * 0.02 for i in range(20)])  # 0.6 s after the old loop: not missed
    report = stats.report(3.5 + 19 * 0.02)
    assert report.nominal_rate == pytest.approx(50.0)
    assert report.achieved_rate == pytest.approx(50.0)
    assert (report.cycles, report.recent_cycles, report.missed_periods) == (50, 20, 0)
    assert loop_level(report)[0] is Level.OK


def test_window_covers_at_least_two_and_a_half_periods():
    stats = LoopStats(2.0, window=2.0)  # 0.5 Hz: a 2 s window would hold one cycle
    run(stats, [0.0, 2.0, 4.0])
    report = stats.report(4.5)
    assert report.window == 5.0 and report.recent_cycles == 3
    assert report.achieved_rate == pytest.approx(0.5)


def test_memory_is_bounded():
    stats = LoopStats(0.001, window=60.0, capacity=1000)
    run(stats, [i * 0.001 for i in range(5000)])
    report = stats.report(4.999)
    assert report.recent_cycles == 1000 and report.cycles == 5000
    assert report.achieved_rate == pytest.approx(1000.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"period": 0.0}, "loop period must be > 0 s"),
    ({"period": float("nan")}, "loop period must be > 0 s"),
    ({"period": 0.1, "window": 0.0}, "window must be > 0 s"),
    ({"period": 0.1, "capacity": 1}, "capacity must be >= 2"),
])
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LoopStats(**kwargs)
