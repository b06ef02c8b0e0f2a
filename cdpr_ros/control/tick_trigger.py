"""When a timer-driven controller computes: the first state after its tick, or a fresh one.

The controller's timer ticks at its control rate and the robot's states arrive at theirs, on
two clocks whose phase is set by when each process started. Computing only on the first state
after each tick (the freshest input, the least latency) loses a period whenever a state lands
just before a tick: the tick waits for the next state, and if that one lands just after the
next tick, two ticks share one state. With both at 500 Hz and the phase near zero that cost
0.6 % of the periods in a 10-minute soak. So a tick also computes at once on a state that has
not been used yet and arrived at most ``fresh`` s before it.
"""

from __future__ import annotations

FRESH_LIMIT_S = 0.001
"""The most ``fresh`` is by default: a state this old is used at the tick, not waited past."""


def fresh_window(period: float) -> float:
    """The default ``fresh`` for a control ``period`` (s): half of it, at most 1 ms."""
    return min(FRESH_LIMIT_S, 0.5 * period)


class TickTrigger:
    """Decides, per timer tick and per state arrival (monotonic s), whether to compute now."""

    def __init__(self, fresh: float) -> None:
        if fresh < 0:
            raise ValueError(f"fresh must be >= 0 s, got {fresh}")
        self.fresh = fresh
        self.armed = False  # a tick is waiting for a state
        self.unused_at: float | None = None  # arrival of the newest state not computed on

    def state(self, now: float) -> bool:
        """A state arrived at ``now``: True to compute on it now."""
        if self.armed:
            self.armed = False
            self.unused_at = None
            return True
        self.unused_at = now
        return False

    def tick(self, now: float) -> bool:
        """The timer ticked at ``now``: True to compute now on the newest state."""
        if self.unused_at is not None and now - self.unused_at <= self.fresh:
            self.unused_at = None
            self.armed = False
            return True
        self.armed = True
        return False
