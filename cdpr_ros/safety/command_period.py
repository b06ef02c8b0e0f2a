"""The command period the robot learns from the commands it accepts, and the watchdog timeout
it gives when neither ``command_timeout`` nor ``expected_command_period`` is set.

:class:`CommandPeriod` keeps the gaps between the stamps of the valid commands (s, passed in by
the caller): the sampling times of the states they were computed from, so the controller's own
period, free of the transport's and the robot's scheduling jitter (commands queued while the
robot was busy keep their real gaps). The learned period is the median of the last
:data:`WINDOW` gaps, or the shortest of the last :data:`RISE_GAPS` if that is longer: one late
command (and the early one after it) does not move it, jitter barely raises it, a rate decrease
raises it within :data:`RISE_GAPS` gaps, a rate increase lowers it only once the new gaps are
the window's majority (the safe direction). A gap longer than the fallback is an outage, not a
period, and is left out. Before :data:`MIN_GAPS` gaps (and after :meth:`CommandPeriod.forget`)
there is no learned period and the timeout is the fallback, :data:`AUTO_TIMEOUT_S`; then it is
:data:`AUTO_TIMEOUT_PERIODS` learned periods, clamped to :data:`MIN_TIMEOUT_S`..
:data:`AUTO_TIMEOUT_S`. The watchdog itself still times the commands' arrivals.

What trips the learned timeout and what does not (the robot node forgets the period on a
change of a :data:`RATE_PARAMETERS` parameter on any node, seen on ``/parameter_events``):

* trips: silence for the timeout (a controller killed or hung, the link lost), the point;
  a rate decrease by more than 2.5x that no such parameter change announced (e.g. a controller
  that slows down by itself), since its first gap is longer than 2.5 old periods; a command
  arriving more than 1.5 periods late (at 83 Hz and faster: later than the 0.03 s floor; on a
  loaded host's normal scheduler a 100 Hz loop does that at times).
* does not trip: jitter and one late command within the timeout; a rate increase of any size;
  a decrease by less than 2.5x; a controller's ``control_rate`` changed, or the
  ``command_arbiter``'s ``active_controller`` switched, to any rate with gaps under the
  fallback, provided the parameter event reaches the robot before its timeout runs out
  (from then until the period is learned again, :data:`MIN_GAPS` gaps, the fallback holds).
"""

from __future__ import annotations

import math
import statistics
from collections import deque

AUTO_TIMEOUT_PERIODS = 2.5
"""Auto timeout: this many command periods (expected or learned): held within 3 periods."""
AUTO_TIMEOUT_S = 0.5
"""Auto timeout before a period is learned, and the most a learned one gives."""
MIN_TIMEOUT_S = 0.03
"""The least a learned period gives (3 periods at 100 Hz): a timer-triggered controller at the
robot's state rate sends some commands two periods apart (a tick that just missed a state
waits for the next), and a loaded 2-core host adds 10 ms and more to that."""
WINDOW = 16
"""Gaps kept: the learned period is their median (unless the last few rise above it)."""
MIN_GAPS = 5
"""Gaps needed before a period is learned."""
RISE_GAPS = 3
"""This many consecutive gaps longer than the median raise the period at once."""
RATE_PARAMETERS = frozenset({"control_rate", "active_controller"})
"""Parameters whose change on any node may change the command rate: the robot relearns."""


class CommandPeriod:
    """The period of the valid commands, learned from their stamps (s)."""

    def __init__(self, window: int = WINDOW, min_gaps: int = MIN_GAPS,
                 rise_gaps: int = RISE_GAPS, periods: float = AUTO_TIMEOUT_PERIODS,
                 low: float = MIN_TIMEOUT_S, high: float = AUTO_TIMEOUT_S) -> None:
        if not 1 <= min_gaps <= window:
            raise ValueError(f"need 1 <= min_gaps <= window, got {min_gaps} and {window}")
        if not 1 <= rise_gaps <= min_gaps:
            raise ValueError(f"need 1 <= rise_gaps <= min_gaps, got {rise_gaps} and "
                             f"{min_gaps}")
        if not (math.isfinite(periods) and periods > 0):
            raise ValueError(f"periods must be a finite number > 0, got {periods}")
        if not (math.isfinite(high) and 0 < low <= high):
            raise ValueError(f"need 0 < low <= high (s), got {low} and {high}")
        self.min_gaps = min_gaps
        self.rise_gaps = rise_gaps
        self.periods = periods
        self.low = low
        self.high = high
        self.period: float | None = None
        """The learned period, s (None: not yet, the fallback applies)."""
        self._gaps: deque[float] = deque(maxlen=window)
        self._last: float | None = None

    def observe(self, stamp: float) -> None:
        """A valid command stamped ``stamp``."""
        last, self._last = self._last, stamp
        if last is None:
            return
        gap = stamp - last
        if not 0.0 <= gap <= self.high:  # an outage (or a stamp out of order): no period
            return
        gaps = self._gaps
        gaps.append(gap)
        if len(gaps) >= self.min_gaps:
            n = len(gaps)
            rise = min(gaps[i] for i in range(n - self.rise_gaps, n))
            self.period = max(statistics.median(gaps), rise)

    def forget(self) -> None:
        """Drop what was learned (the rate may change): the fallback until it is learned again."""
        self._gaps.clear()
        self._last = None
        self.period = None

    @property
    def timeout(self) -> float:
        """The watchdog timeout this period gives, s."""
        if self.period is None:
            return self.high
        return min(self.high, max(self.low, self.periods * self.period))
