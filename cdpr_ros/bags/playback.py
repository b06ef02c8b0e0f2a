"""Playback without ROS: which bag topics play where, the time window, and the clock mapping
bag time to monotonic time through rate changes and pauses."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field

from rosbags.interfaces import Connection

from cdpr_ros.bags.topics import absolute_topic


class PlaybackClock:
    """Bag time <-> monotonic time, with rate changes and pauses (thread-safe)."""

    def __init__(self, bag_start: int, rate: float, paused: bool,
                 now: Callable[[], int] = time.monotonic_ns) -> None:
        self._now = now
        self._lock = threading.Lock()
        self.rate = rate
        self.paused = paused
        self._bag_anchor = bag_start
        self._wall_anchor = now()

    def bag_now(self) -> int:
        with self._lock:
            return self._bag_at(self._now())

    def _bag_at(self, wall: int) -> int:
        if self.paused:
            return self._bag_anchor
        return self._bag_anchor + int((wall - self._wall_anchor) * self.rate)

    def wall_due(self, stamp: int) -> int | None:
        """Monotonic ns when bag time ``stamp`` is due; None while paused."""
        with self._lock:
            if self.paused:
                return None
            return self._wall_anchor + int((stamp - self._bag_anchor) / self.rate)

    def restart(self, bag_start: int) -> None:
        with self._lock:
            self._bag_anchor, self._wall_anchor = bag_start, self._now()

    def _rebase(self) -> None:
        wall = self._now()
        self._bag_anchor, self._wall_anchor = self._bag_at(wall), wall

    def set_rate(self, rate: float) -> None:
        with self._lock:
            self._rebase()
            self.rate = rate

    def set_paused(self, paused: bool) -> None:
        with self._lock:
            self._rebase()
            self.paused = paused


def playback_window(bounds: tuple[int, int] | None, start_offset_s: float,
                    duration_s: float) -> tuple[int, int | None]:
    """(first, stop) bag time in ns: ``start_offset_s`` after the first message, for
    ``duration_s`` (stop None: to the end, for a duration of 0)."""
    start = (bounds[0] if bounds else 0) + int(start_offset_s * 1e9)
    return start, start + int(duration_s * 1e9) if duration_s > 0 else None


@dataclass
class PlaybackPlan:
    """Where each bag connection plays: ``outputs`` are the topics to publish (type and the
    first connection, whose QoS the publisher offers), ``routes`` the output of each played
    connection, ``skipped`` the bag topics that cannot play (and why)."""

    outputs: dict[str, tuple[str, Connection]] = field(default_factory=dict)
    routes: dict[int, str] = field(default_factory=dict)  # Connection.id -> output topic
    skipped: dict[str, str] = field(default_factory=dict)  # bag topic -> its type, and why
    missing: list[str] = field(default_factory=list)  # requested topics not in the bag
    unused_remaps: list[str] = field(default_factory=list)  # remap sources not in the bag


def plan_playback(connections: Sequence[Connection], only: Collection[str],
                  remap: Mapping[str, str], playable: Callable[[str], bool]) -> PlaybackPlan:
    """Plan the playback of ``connections`` (all, or the bag topics in ``only``), renamed by
    ``remap``; a type ``playable`` refuses is skipped, and so is a topic renamed onto an output
    that already plays another type. Names are taken absolute."""
    bag_topics = {absolute_topic(c.topic) for c in connections}
    plan = PlaybackPlan(missing=sorted(set(only) - bag_topics),
                        unused_remaps=sorted(set(remap) - bag_topics))
    for conn in connections:
        name = absolute_topic(conn.topic)
        if only and name not in only:
            continue
        if not playable(conn.msgtype):
            plan.skipped[name] = conn.msgtype
            continue
        out = remap.get(name, name)
        if out in plan.outputs and plan.outputs[out][0] != conn.msgtype:
            plan.skipped[name] = f"{conn.msgtype}, {out} already plays {plan.outputs[out][0]}"
            continue
        plan.outputs.setdefault(out, (conn.msgtype, conn))
        plan.routes[conn.id] = out
    return plan
