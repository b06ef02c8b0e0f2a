"""The safety supervisor: one decision per command and per tick, from the layer's four parts.

:class:`SafetySupervisor` runs every command through :class:`CommandAcceptance`, feeds the
valid ones to the :class:`Watchdog`, and lets a command reach the plant only while nothing
holds: not the e-stop, not the workspace guard, not the watchdog. The caller (simulated robot
or hardware driver) applies the hold, brakes: cable lengths locked, and reports the events it
is given back (one log line each, diagnostics at once).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cdpr_ros.safety.acceptance import CommandAcceptance, Reason
from cdpr_ros.safety.estop import EStop
from cdpr_ros.safety.watchdog import Watchdog
from cdpr_ros.safety.workspace import WorkspaceGuard


class SafetySupervisor:
    """Acceptance, watchdog, e-stop and workspace guard, and whether to hold now."""

    def __init__(self, acceptance: CommandAcceptance, watchdog: Watchdog,
                 guard: WorkspaceGuard) -> None:
        self.acceptance = acceptance
        self.watchdog = watchdog
        self.guard = guard
        self.estop = EStop()
        # what changed since the caller last took them: (a hold began, text)
        self.events: list[tuple[bool, str]] = []
        self.last_reason: Reason | None = None

    @property
    def holding(self) -> bool:
        return self.estop.latched or self.guard.tripped or self.watchdog.holding

    def faults(self, now: float) -> list[str]:
        """Why the robot holds now (empty: it does not)."""
        out = []
        if self.estop.latched:
            out.append(f"e-stop latched ({self.estop.reason})")
        if self.guard.tripped:
            out.append(self.guard.reason)
        if self.watchdog.holding:
            age = self.watchdog.age(now)
            out.append(f"watchdog hold: no valid command for {age:.3f} s "
                       f"(timeout {self.watchdog.timeout:.3g} s; resumes after "
                       f"{self.watchdog.resume_after} consecutive fresh ones)")
        return out

    def on_command(self, tensions: Sequence[float] | np.ndarray, stamp_ns: int, now_ns: int,
                   mono: float, expected_ns: int | None = None) -> np.ndarray | None:
        """The tensions to apply (None: rejected, or held); ``mono`` is the watchdog's clock."""
        verdict = self.acceptance.check(tensions, stamp_ns, now_ns, expected_ns)
        self.last_reason = verdict.reason
        if verdict.tensions is None:
            return None
        if self.watchdog.on_valid(mono):
            self.events.append((False, f"watchdog: {self.watchdog.resume_after} consecutive "
                                "fresh commands, resuming"))
        if self.holding:
            return None
        return verdict.tensions

    def on_malformed(self) -> None:
        """A command whose bytes were not a command: rejected (counted), nothing changes."""
        self.last_reason = self.acceptance.malformed().reason

    def tick(self, mono: float) -> bool:
        """Check the watchdog at ``mono``; True if it tripped now (the caller holds)."""
        if self.watchdog.check(mono):
            self.events.append((True, self.faults(mono)[-1]))
            return True
        return False

    def check_position(self, position: np.ndarray) -> np.ndarray | None:
        """None if inside the guarded box, else where to stop (trips the guard once)."""
        was = self.guard.tripped
        stop = self.guard.check(position)
        if stop is not None and not was:
            self.events.append((True, self.guard.reason + ": holding"))
        return stop

    def trigger_estop(self, reason: str) -> bool:
        if self.estop.trigger(reason):
            self.events.append((True, f"e-stop latched ({reason}): holding"))
            return True
        return False

    def reset_faults(self) -> str:
        """Clear the e-stop and the workspace fault; say what was cleared."""
        cleared = [name for name, was in (("e-stop", self.estop.reset()),
                                          ("workspace fault", self.guard.clear())) if was]
        if cleared:
            self.events.append((False, f"{' and '.join(cleared)} cleared"))
        return ", ".join(cleared) or "nothing latched"

    def take_events(self) -> list[tuple[bool, str]]:
        out, self.events = self.events, []
        return out

    def counts(self) -> dict[str, int]:
        """Cumulative counts for diagnostics: accepted, adjusted, rejected (total and by reason),
        watchdog / workspace / e-stop events."""
        c = self.acceptance.counts
        out = {"commands": c.accepted, "rejected": c.rejected_total, "clipped": c.clipped,
               "rate_limited": c.rate_limited}
        out.update({f"rejected_{r.value}": n for r, n in c.rejected.items()})
        out.update(watchdog_trips=self.watchdog.trips, workspace_trips=self.guard.trips,
                   estops=self.estop.count)
        return out
