"""Playback without ROS: which bag topics play where, the time window, the clock mapping
bag time to monotonic time through rate changes and pauses, and the summary of what was
delivered."""

from __future__ import annotations

import heapq
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from rosbags.interfaces import Connection

from cdpr_ros.bags.topics import absolute_topic

T = TypeVar("T")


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
    connection by (bag index, Connection.id), ``skipped`` the bag topics that cannot play (and
    why)."""

    outputs: dict[str, tuple[str, Connection]] = field(default_factory=dict)
    routes: dict[tuple[int, int], str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)  # bag topic -> its type, and why
    missing: list[str] = field(default_factory=list)  # requested topics in none of the bags
    unused_remaps: list[str] = field(default_factory=list)  # remap sources in none of them

    def skipped_list(self) -> str:
        """The skipped topics as '/topic [type]', by name."""
        return ", ".join(f"{t} [{m}]" for t, m in sorted(self.skipped.items()))

    def why_nothing(self, selection: Mapping[str, Any], bag_topics: Iterable[str]) -> str:
        """Why no topic plays: the types that cannot, or the selection (the ``topics``,
        ``regex`` and ``exclude`` values) that chose none of ``bag_topics``."""
        if self.skipped:
            return f"no type this Python can publish: {self.skipped_list()}"
        chosen = [f"topics {list(selection['topics'])}"] if selection["topics"] else []
        chosen += [f"{k} {selection[k]!r}" for k in ("regex", "exclude") if selection[k]]
        verb = "selects" if len(chosen) == 1 else "select"
        return (f"{' and '.join(chosen)} {verb} none of its topics "
                f"({', '.join(sorted(set(bag_topics)))})")


def plan_playback(bags: Sequence[Sequence[Connection]], only: Collection[str],
                  remap: Mapping[str, str], playable: Callable[[str], bool],
                  regex: re.Pattern[str] | None = None,
                  exclude: re.Pattern[str] | None = None) -> PlaybackPlan:
    """Plan the playback of the connections of one or more ``bags`` (each a list of
    connections): all topics, or those in ``only`` or matching ``regex`` (re.fullmatch), never
    one matching ``exclude``; renamed by ``remap``. A type ``playable`` refuses is skipped, and
    so is a topic renamed onto an output that already plays another type. Names are taken
    absolute."""
    bag_topics = {absolute_topic(c.topic) for conns in bags for c in conns}
    plan = PlaybackPlan(missing=sorted(set(only) - bag_topics),
                        unused_remaps=sorted(set(remap) - bag_topics))
    selective = bool(only) or regex is not None
    for index, conns in enumerate(bags):
        for conn in conns:
            name = absolute_topic(conn.topic)
            if selective and name not in only and not (regex and regex.fullmatch(name)):
                continue
            if exclude is not None and exclude.fullmatch(name):
                continue
            if not playable(conn.msgtype):
                plan.skipped[name] = conn.msgtype
                continue
            out = remap.get(name, name)
            if out in plan.outputs and plan.outputs[out][0] != conn.msgtype:
                plan.skipped[name] = (f"{conn.msgtype}, {out} already plays "
                                      f"{plan.outputs[out][0]}")
                continue
            plan.outputs.setdefault(out, (conn.msgtype, conn))
            plan.routes[(index, conn.id)] = out
    return plan


Message = tuple[Connection, int, bytes]  # (connection, bag time ns, serialized bytes)


def merge_by_time(streams: Sequence[Iterable[Message]]) -> Iterator[tuple[int, Message]]:
    """The messages of several bags' streams as one, by bag time (ties: the earlier bag
    first), each with the index of its stream."""
    tagged = [_tag(index, stream) for index, stream in enumerate(streams)]
    return heapq.merge(*tagged, key=lambda item: item[1][1])


def _tag(index: int, stream: Iterable[Message]) -> Iterator[tuple[int, Message]]:
    for message in stream:
        yield index, message


class Prefetch(Generic[T]):
    """Items of ``source`` read ahead by their consumer itself, while it waits anyway: the
    player calls :meth:`fill` before it sleeps until a message is due, up to a deadline short
    of that, so what reading costs (a split file opened, its index read: about 1 ms here) is
    paid while nothing is due. No thread: a reader thread competing for the GIL delayed due
    messages (playback timing p99 from 0.3 to 2 ms in the tests). An error of ``source`` is
    raised where it is read, by :meth:`fill` or ``next``."""

    def __init__(self, source: Iterable[T], depth: int = 1000,
                 now: Callable[[], int] = time.monotonic_ns) -> None:
        self._items = iter(source)
        self._buffer: deque[T] = deque()
        self._depth = depth
        self._now = now
        self._ended = False

    def fill(self, deadline_ns: int) -> None:
        """Read ahead until ``deadline_ns`` (monotonic), ``depth`` items or the end."""
        while not self._ended and len(self._buffer) < self._depth and self._now() < deadline_ns:
            try:
                self._buffer.append(next(self._items))
            except StopIteration:
                self._ended = True

    def __iter__(self) -> Prefetch[T]:
        return self

    def __next__(self) -> T:
        if self._buffer:
            return self._buffer.popleft()
        if self._ended:
            raise StopIteration
        return next(self._items)


ACK_POLL = 0.02  # s between acknowledgement checks


@dataclass
class Delivery:
    """What a playback publisher sent on one topic and what its readers acknowledged."""

    topic: str
    qos: str  # the publisher's QoS in words (qos_words)
    published: int
    subscribers: int  # matched when playback ended
    acked: bool | None  # all acknowledged by every subscriber in time; None: best effort


def qos_words(profile: Any) -> str:
    """An rclpy QoSProfile as 'reliable, volatile, keep_last 1000' (duck-typed)."""
    return (f"{profile.reliability.name}, {profile.durability.name}, {profile.history.name}"
            f" {profile.depth}").lower()


def poll_until(checks: Mapping[str, Callable[[], bool]], deadline: float,
               wait: Callable[[float], bool], now: Callable[[], float] = time.monotonic,
               ) -> set[str]:
    """The keys of ``checks`` that passed, all polled together until each has passed or
    ``now()`` reaches ``deadline``; ``wait(s)`` sleeps between rounds (True: give up)."""
    passed: set[str] = set()
    while True:
        passed |= {key for key, check in checks.items() if key not in passed and check()}
        if len(passed) == len(checks) or now() >= deadline or wait(ACK_POLL):
            return passed


def delivery_report(deliveries: Sequence[Delivery], ack_timeout_s: float) -> tuple[str, bool]:
    """The player's last line: per topic what was published and what its subscribers
    acknowledged, or that it cannot be known (best effort, no subscriber); and False if a
    reliable topic's subscribers did not acknowledge everything within ``ack_timeout_s``."""
    parts, complete, acked = [], True, False
    for d in deliveries:
        if not d.published:
            parts.append(f"{d.topic}: 0 published")
            continue
        if d.acked is None:
            fate = "delivery unknown (best effort: nothing is acknowledged)"
        elif not d.subscribers:
            fate = "delivery unknown (no subscriber when playback ended)"
        elif d.acked:
            fate, acked = f"all acknowledged by its {d.subscribers} subscriber(s)", True
        else:
            complete = False
            fate = (f"NOT all acknowledged by its {d.subscribers} subscriber(s) within "
                    f"ack_timeout {ack_timeout_s:g} s")
        parts.append(f"{d.topic}: {d.published} published, {fate} [{d.qos}]")
    total = sum(d.published for d in deliveries)
    note = ("; acknowledged means queued at the subscriber: one that keeps the last N drops "
            "the oldest when more than N arrive before it takes them") if acked else ""
    return f"playback done: {total} message(s) published; " + "; ".join(parts) + note, complete
