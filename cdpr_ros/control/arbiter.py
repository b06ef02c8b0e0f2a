"""The command arbiter's rules: which controller's commands reach the robot, and switching.

Every controller runs all the time (hot standby) and its commands are offered here; only the
active one's are forwarded, and only commands newer than the last one forwarded. A switch:

* is refused, with the reason, for an unknown name or a controller that has sent nothing
  within ``max_command_age``;
* forwards the incoming controller's newest command at once, so no control period goes
  without a command; in lockstep only if it is for a stamp not yet commanded;
* after it, nothing from the old controller is forwarded.

No clock is read here: the caller passes the (monotonic) time in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

C = TypeVar("C")


@dataclass(frozen=True)
class Offered(Generic[C]):
    """A controller's newest command, its stamp (ns) and when it arrived (s)."""

    command: C
    stamp_ns: int
    received: float


class Arbiter(Generic[C]):
    """Forward the active controller's commands; switch by name (``C``: the command type)."""

    def __init__(self, controllers: Sequence[str], active: str) -> None:
        names = list(controllers)
        if not names or len(set(names)) != len(names):
            raise ValueError(f"controllers must be distinct names, got {names}")
        if active not in names:
            raise ValueError(f"active_controller {active!r} is not in {names}")
        self.names = names
        self.active = active
        self.latest: dict[str, Offered[C]] = {}
        self.forwarded_stamp = -1

    def _forward(self, offered: Offered[C]) -> C:
        self.forwarded_stamp = offered.stamp_ns
        return offered.command

    def offer(self, name: str, command: C, stamp_ns: int, now: float) -> C | None:
        """``name`` sent ``command`` for ``stamp_ns``; the command to forward, or None."""
        offered = Offered(command, stamp_ns, now)
        self.latest[name] = offered
        if name == self.active and stamp_ns > self.forwarded_stamp:
            return self._forward(offered)
        return None

    def refusal(self, name: str, now: float, max_command_age: float) -> str | None:
        """Why switching to ``name`` at ``now`` is refused, or None if it may be."""
        if name not in self.names:
            return f"unknown controller {name!r}; known: {', '.join(self.names)}"
        if name == self.active:
            return None
        last = self.latest.get(name)
        if last is None or now - last.received > max_command_age:
            return (f"controller {name!r} has not published within {max_command_age} s; "
                    f"is it running?")
        return None

    def switch(self, name: str, lockstep: bool) -> C | None:
        """Make ``name`` (not refused) active; its newest command to forward now, or None.

        Real time: the incoming controller's phase may lag the old one's, but its newest
        command is fresh, so it goes out now and its next ones follow. Lockstep: only a command
        for a stamp the robot has not been commanded for.
        """
        if name == self.active:
            return None
        self.active = name
        last = self.latest[name]
        if last.stamp_ns > self.forwarded_stamp or not lockstep:
            return self._forward(last)
        return None
