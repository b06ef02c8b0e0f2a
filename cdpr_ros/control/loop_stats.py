"""How a controller loop keeps its period: achieved rate, compute time, missed periods, level.

:class:`LoopStats` records each cycle's start (monotonic s) and compute time (s) and reports over
a recent window (``window`` s, at least 2.5 periods so it holds two cycles; memory bounded by
``capacity`` cycles):

- achieved rate (Hz): ``(n - 1) / (t_last - t_first)`` over the window's ``n`` cycles; while the
  next cycle is overdue (more than 1.5 periods since the last) ``now`` replaces ``t_last``, so a
  loop that stopped shows its rate falling. 0 with fewer than 2 cycles;
- compute time p50 / p99 / max (s) over the window's cycles;
- missed periods: a cycle that starts ``gap`` > 1.5 periods after the previous one adds
  ``round(gap / period) - 1``; cumulative and within the window. Not counted when
  ``count_missed`` is false (lockstep: steps are driven by the commands, so there is no period
  in wall time to miss);
- cycles: cumulative and within the window.

Level (:class:`~cdpr_ros.safety.status.Level`, diagnostic_msgs conventions), in this order:

1. WARN if any of: a caller's warning (e.g. a policy run at a period it was not trained for);
   the achieved rate below 90 % of nominal (only with ``count_missed``, i.e. in real time, and
   at least 2 cycles in the window); the compute time p99 above 50 % of the period; missed
   periods within the window;
2. STALE if no cycle within the window (idle: no state came, e.g. the robot is gone; with a
   WARN the message says so too);
3. else OK.

Nothing is sticky: a WARN ends one window after its cause. A change of period
(:meth:`LoopStats.set_period`) starts a new window, as the old cycles were run at another rate.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cdpr_ros.safety.status import Level

LATE_PERIODS = 1.5
"""A cycle later than this many periods after the previous one missed periods."""
RATE_FRACTION = 0.9
"""WARN below this fraction of the nominal rate."""
COMPUTE_FRACTION = 0.5
"""WARN when the compute time p99 exceeds this fraction of the period."""
MIN_WINDOW_PERIODS = 2.5
"""The window is at least this many periods long."""


@dataclass(frozen=True)
class LoopReport:
    """The loop over the recent window (rates in Hz, times in s)."""

    nominal_rate: float
    achieved_rate: float
    compute_p50: float
    compute_p99: float
    compute_max: float
    cycles: int
    recent_cycles: int
    missed_periods: int
    recent_missed_periods: int
    last_cycle_age: float | None
    """Seconds since the last cycle started, None before the first."""
    window: float
    """The window actually used, s."""
    count_missed: bool


class LoopStats:
    """Cycle starts and compute times of a loop at a nominal ``period`` (s)."""

    def __init__(self, period: float, window: float = 2.0, *, count_missed: bool = True,
                 capacity: int = 65536) -> None:
        if not window > 0:
            raise ValueError(f"loop stats window must be > 0 s, got {window}")
        if capacity < 2:
            raise ValueError(f"loop stats capacity must be >= 2 cycles, got {capacity}")
        self.window = float(window)
        self.count_missed = count_missed
        self.period = self._checked(period)
        self.cycles = 0
        self.missed_periods = 0
        self._last_start: float | None = None
        # (start, compute, missed) of the recent cycles, oldest first
        self._recent: deque[tuple[float, float, int]] = deque(maxlen=capacity)

    @staticmethod
    def _checked(period: float) -> float:
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"loop period must be > 0 s, got {period}")
        return float(period)

    @property
    def span(self) -> float:
        """The window used, s: ``window``, or 2.5 periods if that is longer."""
        return max(self.window, MIN_WINDOW_PERIODS * self.period)

    def set_period(self, period: float) -> None:
        """A new nominal period: the window starts afresh (cumulative counts are kept)."""
        self.period = self._checked(period)
        self._recent.clear()
        self._last_start = None

    def record(self, start: float, compute: float) -> None:
        """One cycle that started at ``start`` (monotonic s) and computed for ``compute`` s."""
        missed = 0
        if self.count_missed and self._last_start is not None:
            gap = start - self._last_start
            if gap > LATE_PERIODS * self.period:
                missed = max(0, round(gap / self.period) - 1)
        self._last_start = start
        self.cycles += 1
        self.missed_periods += missed
        self._recent.append((start, float(compute), missed))
        self._trim(start)

    def _trim(self, now: float) -> None:
        horizon = now - self.span
        while self._recent and self._recent[0][0] <= horizon:
            self._recent.popleft()

    def report(self, now: float) -> LoopReport:
        """The loop over the window ending at ``now`` (monotonic s)."""
        self._trim(now)
        recent = self._recent
        n = len(recent)
        rate = 0.0
        if n >= 2:
            first, last = recent[0][0], recent[-1][0]
            end = now if now - last > LATE_PERIODS * self.period else last
            rate = (n - 1) / (end - first) if end > first else 0.0
        if n:
            compute = np.fromiter((c for _, c, _ in recent), dtype=np.float64, count=n)
            p50, p99 = (float(v) for v in np.percentile(compute, (50.0, 99.0)))
            worst = float(compute.max())
        else:
            p50 = p99 = worst = 0.0
        return LoopReport(
            nominal_rate=1.0 / self.period, achieved_rate=rate, compute_p50=p50,
            compute_p99=p99, compute_max=worst, cycles=self.cycles, recent_cycles=n,
            missed_periods=self.missed_periods,
            recent_missed_periods=sum(m for _, _, m in recent),
            last_cycle_age=None if self._last_start is None else now - self._last_start,
            window=self.span, count_missed=self.count_missed)


def loop_level(report: LoopReport, warnings: Sequence[str] = (),
               idle_reason: str = "") -> tuple[Level, str]:
    """The level and message of ``report`` by the module's rule; ``warnings``: the caller's,
    ``idle_reason``: why nothing was computed, for the message (e.g. ``no state for 3 s``)."""
    period = 1.0 / report.nominal_rate
    reasons = list(warnings)
    if (report.count_missed and report.recent_cycles >= 2
            and report.achieved_rate < RATE_FRACTION * report.nominal_rate):
        reasons.append(f"achieved rate {report.achieved_rate:.3g} Hz is below "
                       f"{RATE_FRACTION:.0%} of {report.nominal_rate:g} Hz")
    if report.recent_cycles and report.compute_p99 > COMPUTE_FRACTION * period:
        reasons.append(f"compute time p99 {report.compute_p99 * 1e3:.3g} ms is over "
                       f"{COMPUTE_FRACTION:.0%} of the {period * 1e3:g} ms period")
    if report.recent_missed_periods > 0:
        reasons.append(f"{report.recent_missed_periods} missed periods within "
                       f"{report.window:g} s")
    idle = f"nothing computed within {report.window:g} s" + (
        f" ({idle_reason})" if idle_reason else "")
    if reasons:
        return Level.WARN, "; ".join(reasons + ([idle] if report.recent_cycles == 0 else []))
    if report.recent_cycles == 0:
        return Level.STALE, idle
    clock = "" if report.count_missed else " of wall time (lockstep)"
    return Level.OK, f"running at {report.achieved_rate:.3g} Hz{clock}"
