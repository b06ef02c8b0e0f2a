"""Command watchdog: no valid command for ``timeout`` -> safe hold, left on N fresh ones.

Times are seconds of one monotonic clock passed in by the caller. The watchdog arms on the
first valid command (before it the robot is braked or idle by its own start-up rule). Once
armed, :meth:`check` trips it when the last valid command is older than ``timeout``; then it
holds until ``resume_after`` consecutive valid commands have arrived, each within ``timeout``
of the previous one (a slower trickle never resumes). ``timeout`` 0 = off.
"""

from __future__ import annotations

import math


class Watchdog:
    """Tracks the freshness of valid commands; :attr:`holding` says whether to hold."""

    def __init__(self, timeout: float, resume_after: int = 3) -> None:
        self.timeout = timeout
        self.resume_after = resume_after
        self.holding = False
        self.trips = 0
        self._last: float | None = None
        self._streak = 0
        self.validate(timeout, resume_after)

    @staticmethod
    def validate(timeout: float, resume_after: int) -> None:
        if not (math.isfinite(timeout) and timeout >= 0):
            raise ValueError(f"command timeout must be a finite number >= 0 s, got {timeout}")
        if resume_after < 1:
            raise ValueError(f"resume_after must be >= 1 command, got {resume_after}")

    @property
    def armed(self) -> bool:
        return self._last is not None

    def on_valid(self, now: float) -> bool:
        """A valid command at ``now``; True if it ends a hold (the command may be applied)."""
        if self._last is not None and now - self._last > self.timeout > 0:
            self._streak = 0
        self._last = now
        if not self.holding:
            return False
        self._streak += 1
        if self._streak >= self.resume_after:
            self.holding = False
            return True
        return False

    def check(self, now: float) -> bool:
        """True if the watchdog trips at ``now`` (it was not holding and the command is old)."""
        if self.holding or self._last is None or self.timeout <= 0:
            return False
        if now - self._last > self.timeout:
            self.holding = True
            self.trips += 1
            self._streak = 0
            return True
        return False

    def disarm(self) -> None:
        """Forget the commands seen (after a reset): not armed, not holding."""
        self._last = None
        self.holding = False
        self._streak = 0

    def age(self, now: float) -> float | None:
        """Seconds since the last valid command (None before the first)."""
        return None if self._last is None else now - self._last
