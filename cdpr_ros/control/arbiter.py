"""The command arbiter's rules: which controller's commands reach the robot, switching, failover.

Every controller runs all the time (hot standby) and its commands are offered here; only the
active one's are forwarded, and only commands newer than the last one forwarded.

**Fresh.** A controller is fresh when it is keeping up with its own rhythm, judged against its
*observed* period (the median of its last inter-command intervals, outages longer than
``max_command_age`` left out), so it needs two commands before it can be fresh:

* real time: its last command arrived at most ``stale_periods`` of its periods ago, and at
  most ``max_command_age`` ago;
* lockstep: its newest stamp lags the newest stamp forwarded by at most ``stale_periods`` of its
  stamp steps (wall time means nothing when the robot waits for commands).

A controller that died less than one period ago cannot be told from a live one between two
commands; that case is caught by confirmation (below), not by freshness.

**Switch** (by name, from outside): refused, with the reason, for an unknown name or a
controller that is not fresh. Accepted: the incoming controller's newest command is forwarded at
once if it is for a newer stamp than the last one forwarded (the robot refuses older ones; a
controller lagging in phase is forwarded from its next command), nothing of the old one after.
It must be *confirmed* by a new command from the incoming controller within its fresh window
(real time: ``min(stale_periods x period, max_command_age)``; lockstep: ``max_command_age``);
if not, the switch is undone (the previous controller is active again, if it is a failover
candidate), else the failover rule below applies at once.

**Failover** (:meth:`Arbiter.check`, run from a timer since silence produces no callback): when
the active controller has sent nothing for ``max_command_age`` (counted from when it became
active; at start-up only once it has been heard, since DDS discovery can take longer), the
first failover candidate of ``fallbacks`` becomes active and its newest command is forwarded
(if newer, as above). A candidate is, in real time, a fresh controller; in lockstep, one holding
a command for a stamp not yet commanded (it answered the state the robot waits on; so a stalled
robot, which silences everyone, is no reason to fail over). With no candidate nothing is
forwarded (the robot's watchdog holds) until the active controller sends again or a fallback
becomes a candidate (checked on every :meth:`check`).

``requested`` is the controller last chosen from outside (start-up or a switch). What is
forwarded now is reported by :meth:`Arbiter.health`: OK, WARN after a failover or revert (until
the next switch from outside), ERROR while nothing is forwarded. No clock is read here: the
caller passes the (monotonic) time in.
"""

from __future__ import annotations

import statistics
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Generic, TypeVar

C = TypeVar("C")
HISTORY = 8  # inter-command intervals kept per controller for its observed period


class Level(IntEnum):
    """Health levels, numbered as ``diagnostic_msgs/DiagnosticStatus``."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class Offered(Generic[C]):
    """A controller's newest command, its stamp (ns) and when it arrived (s)."""

    command: C
    stamp_ns: int
    received: float


@dataclass
class Track(Generic[C]):
    """What one controller has sent: its newest command and its recent rhythm."""

    latest: Offered[C]
    count: int = 1
    intervals: deque[float] = field(default_factory=lambda: deque(maxlen=HISTORY))
    steps: deque[int] = field(default_factory=lambda: deque(maxlen=HISTORY))


@dataclass(frozen=True)
class Change(Generic[C]):
    """A change the arbiter made by itself: ``kind`` failover, revert, stop or resume.

    ``new`` is None when nothing is forwarded any more; ``command`` goes out at once if set.
    """

    kind: str
    old: str
    new: str | None
    reason: str
    command: C | None = None


class Arbiter(Generic[C]):
    """Forward the active controller's commands; switch by name; fail over (``C``: command)."""

    def __init__(self, controllers: Sequence[str], active: str, fallbacks: Sequence[str] = (),
                 *, max_command_age: float = 0.5, stale_periods: float = 2.0,
                 now: float = 0.0) -> None:
        names = list(controllers)
        if not names or len(set(names)) != len(names) or not all(names):
            raise ValueError(f"controllers must be distinct non-empty names, got {names}")
        if active not in names:
            raise ValueError(f"active_controller {active!r} is not in {names}")
        unknown = [f for f in fallbacks if f not in names]
        if unknown or len(set(fallbacks)) != len(fallbacks):
            raise ValueError(f"fallback_controllers must be distinct names of controllers "
                             f"{names}, got {list(fallbacks)}")
        self.names = names
        self.fallbacks = list(fallbacks)
        self.active = self.requested = active
        self.max_command_age = max_command_age
        self.stale_periods = stale_periods
        self.forwarding = True
        self.since = now  # when ``active`` became active
        self.pending: tuple[str, float] | None = None  # (previous, switch time) unconfirmed
        self.reason = ""  # why the last change the arbiter made by itself happened
        self.automatic = False  # a failover or revert since the last switch from outside
        self.tracks: dict[str, Track[C]] = {}
        self.forwarded_stamp = -1

    # ---------------------------------------------------------------------- forwarding
    @property
    def forwarding_to(self) -> str | None:
        """The controller whose commands are forwarded now, or None."""
        return self.active if self.forwarding else None

    def _forward(self, offered: Offered[C]) -> C:
        self.forwarded_stamp = offered.stamp_ns
        return offered.command

    def offer(self, name: str, command: C, stamp_ns: int, now: float) -> C | None:
        """``name`` sent ``command`` for ``stamp_ns``; the command to forward, or None.

        The active controller sending again while nothing is forwarded resumes forwarding.
        """
        offered = Offered(command, stamp_ns, now)
        track = self.tracks.get(name)
        if track is None:
            self.tracks[name] = Track(offered)
        else:
            gap = now - track.latest.received
            if gap <= self.max_command_age:  # an outage is not a period
                track.intervals.append(gap)
                track.steps.append(stamp_ns - track.latest.stamp_ns)
            track.latest = offered
            track.count += 1
        if name != self.active:
            return None
        self.pending = None  # confirmed
        if not self.forwarding:
            self.forwarding = True
            self.reason = f"{name!r} sends again"
        if stamp_ns > self.forwarded_stamp:
            return self._forward(offered)
        return None

    # ---------------------------------------------------------------------- freshness
    def period(self, name: str) -> float | None:
        """``name``'s observed period (s), or None before two commands."""
        track = self.tracks.get(name)
        return statistics.median(track.intervals) if track and track.intervals else None

    def window(self, name: str) -> float:
        """How old (s) ``name``'s last command may be for it to be fresh in real time."""
        period = self.period(name)
        if period is None:
            return 0.0
        return min(self.stale_periods * period, self.max_command_age)

    def staleness(self, name: str, now: float, lockstep: bool) -> str | None:
        """Why ``name`` is not fresh at ``now``, or None if it is."""
        track = self.tracks.get(name)
        if track is None:
            return f"controller {name!r} has not published; is it running?"
        if not track.intervals:
            return f"controller {name!r} has sent too few commands to know its period yet"
        if lockstep:
            step = statistics.median(track.steps)
            lag = self.forwarded_stamp - track.latest.stamp_ns
            if step > 0 and lag > self.stale_periods * step:
                return (f"controller {name!r} lags the robot by {lag / 1e9:.3f} s of sim time "
                        f"(> {self.stale_periods:g} of its steps of {step / 1e9:.3f} s)")
            return None
        age = now - track.latest.received
        if age > self.window(name):
            period = self.period(name) or 0.0
            return (f"controller {name!r} has not published for {age:.3f} s (> "
                    f"{self.stale_periods:g} of its periods of {period:.3f} s, max_command_age "
                    f"{self.max_command_age:g} s); is it running?")
        return None

    def _candidate(self, name: str, now: float, lockstep: bool) -> bool:
        if lockstep:
            track = self.tracks.get(name)
            return track is not None and track.latest.stamp_ns > self.forwarded_stamp
        return self.staleness(name, now, lockstep) is None

    # ---------------------------------------------------------------------- switching
    def refusal(self, name: str, now: float, lockstep: bool = False) -> str | None:
        """Why switching to ``name`` at ``now`` is refused, or None if it may be."""
        if name not in self.names:
            return f"unknown controller {name!r}; known: {', '.join(self.names)}"
        if name == self.active:
            return None
        return self.staleness(name, now, lockstep)

    def switch(self, name: str, now: float) -> C | None:
        """Make ``name`` (not refused) active on request; its newest command to forward now.

        Only a command for a stamp newer than the last forwarded goes out (the robot refuses
        older ones); the switch then awaits confirmation by the incoming controller.
        """
        self.requested, self.automatic = name, False
        if name == self.active:
            return None
        self.pending = (self.active, now)
        return self._take(name, now)

    def _take(self, name: str, now: float) -> C | None:
        self.active, self.since, self.forwarding = name, now, True
        last = self.tracks[name].latest
        return self._forward(last) if last.stamp_ns > self.forwarded_stamp else None

    # ---------------------------------------------------------------------- failover
    def silence(self, now: float) -> float:
        """How long (s) the active controller has sent nothing since it became active."""
        track = self.tracks.get(self.active)
        last = self.since if track is None else max(self.since, track.latest.received)
        return now - last

    def check(self, now: float, lockstep: bool) -> Change[C] | None:
        """The periodic rule: revert an unconfirmed switch, fail over or stop; None if nothing."""
        old = self.active
        if self.pending is not None:
            previous, at = self.pending
            limit = self.max_command_age if lockstep else self.window(old)
            if now - at > limit:
                self.pending = None
                why = f"switch to {old!r} not confirmed: no command within {limit:.3f} s"
                if previous != old and self._candidate(previous, now, lockstep):
                    self.reason, self.automatic = f"{why}; back to {previous!r}", True
                    return Change("revert", old, previous, self.reason,
                                  self._take(previous, now))
                return self._fail_over(old, now, lockstep, why)
        silent = self.silence(now)
        heard = old in self.tracks  # at start-up, DDS discovery is no controller's failure
        if self.forwarding and heard and silent > self.max_command_age:
            why = f"{old!r} silent for {silent:.3f} s (max_command_age {self.max_command_age:g} s)"
            return self._fail_over(old, now, lockstep, why)
        if not self.forwarding:
            return self._fail_over(old, now, lockstep, self.reason)
        return None

    def _fail_over(self, old: str, now: float, lockstep: bool, why: str) -> Change[C] | None:
        for name in self.fallbacks:
            if name != old and self._candidate(name, now, lockstep):
                self.reason, self.automatic = f"{why}; failed over to {name!r}", True
                return Change("failover", old, name, self.reason, self._take(name, now))
        if not self.forwarding:
            return None  # still nothing to forward: already reported
        self.forwarding = False
        tried = ", ".join(repr(f) for f in self.fallbacks if f != old)
        if tried:
            self.reason = f"{why}; no fresh fallback among {tried}"
        elif self.fallbacks:
            self.reason = f"{why}; no fresh fallback (the only one is {old!r} itself)"
        else:
            self.reason = f"{why}; no fallback_controllers"
        return Change("stop", old, None, self.reason)

    def health(self, now: float) -> tuple[Level, str, dict[str, str]]:
        """Level, message and key/values saying what is forwarded now, and why."""
        values = {"active": self.active, "requested": self.requested,
                  "forwarding": self.forwarding_to or ""}
        for name in self.names:
            track = self.tracks.get(name)
            values[f"{name} age"] = "never" if track is None else \
                f"{now - track.latest.received:.3f}"
        if not self.forwarding:
            return Level.ERROR, f"nothing forwarded: {self.reason}", values
        if self.active not in self.tracks:
            return Level.WARN, f"waiting for the first command from {self.active!r}", values
        if self.automatic:
            return Level.WARN, f"forwarding {self.active!r}: {self.reason}", values
        return Level.OK, f"forwarding {self.active!r}", values
