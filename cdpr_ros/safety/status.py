"""What the robot boundary reports: the level now, from the holds and a recent window of counts.

Levels follow diagnostic_msgs/DiagnosticStatus (OK 0, WARN 1, ERROR 2, STALE 3). The rule:
ERROR while holding for a fault (watchdog, e-stop, workspace); else WARN if anything was
rejected, clipped, rate limited or a gap counted within the window; else STALE if no valid
command arrived within the window (idle, or waiting for the first); else OK. Nothing is sticky:
a WARN ends one window after its cause. The window costs nothing per command: it compares the
cumulative counts with a snapshot taken at least ``window`` seconds before.
"""

from __future__ import annotations

import enum
from collections import deque


class Level(enum.IntEnum):
    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


WARN_KEYS = ("rejected", "clipped", "rate_limited", "gaps")
"""Counts whose increase within the window is a WARN."""


class RecentWindow:
    """Increases of cumulative counts over (at least) the last ``window`` seconds."""

    def __init__(self, window: float = 2.0) -> None:
        if not window > 0:
            raise ValueError(f"diagnostics window must be > 0 s, got {window}")
        self.window = window
        self._snapshots: deque[tuple[float, dict[str, int]]] = deque()

    def update(self, now: float, totals: dict[str, int]) -> dict[str, int]:
        """Record ``totals`` at ``now``; return each count's increase over the window."""
        self._snapshots.append((now, dict(totals)))
        while len(self._snapshots) > 1 and self._snapshots[1][0] <= now - self.window:
            self._snapshots.popleft()
        base = self._snapshots[0][1]
        return {k: v - base.get(k, 0) for k, v in totals.items()}


def level_of(faults: list[str], recent: dict[str, int]) -> tuple[Level, str]:
    """The level and message from the active faults and the window's increases."""
    if faults:
        return Level.ERROR, "; ".join(faults)
    warned = [f"{recent[k]} {k}" for k in WARN_KEYS if recent.get(k, 0) > 0]
    if warned:
        return Level.WARN, "recently " + ", ".join(warned)
    if recent.get("commands", 0) <= 0:
        return Level.STALE, "no valid command recently"
    return Level.OK, "commands applied"
