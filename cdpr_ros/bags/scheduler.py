"""The player's playback thread without ROS: each message of the bags published when its bag
time is due on a :class:`~cdpr_ros.bags.playback.PlaybackClock` (rate changes, pauses), with
seeks, bursts while paused and /clock between messages; the publishing itself is the caller's
(``bag_player`` hands in its publishers' calls)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

from rosbags.interfaces import Connection

from cdpr_ros.bags.playback import Message, PlaybackClock, Prefetch, merge_by_time
from cdpr_ros.bags.reader import BagReader

PAUSED_POLL = 0.1  # s
READ_AHEAD = 1000  # messages read before they are due (split files opened ahead of time)
PREFETCH_MARGIN_NS = 3_000_000  # read ahead only until this long before the next message
BURST_TIMEOUT = 10.0  # s a burst waits for its messages
DUE, STOPPED, SEEK = "due", "stopped", "seek"


class PlaybackScheduler:
    """Plays the connections ``conns[i]`` of each of ``bags[i]`` over the bag-time ``window``
    (first, stop or None: to the end) on ``clock``.

    ``publish(bag index, connection, data)`` sends one message; ``publish_clock(bag time)``,
    if given, sends /clock: before each message with ``clock_rate`` 0, else ``clock_rate``
    times a second of wall time. Each message is slept for, the last ``spin_ns`` busy-waited.
    ``stop`` (set by the owner) ends the playback; :meth:`wake` makes a waiting playback look
    again at the clock (after a rate change, pause or resume).
    """

    def __init__(self, bags: Sequence[BagReader], conns: Sequence[Sequence[Connection]],
                 window: tuple[int, int | None], clock: PlaybackClock,
                 publish: Callable[[int, Connection, bytes], None],
                 publish_clock: Callable[[int], None] | None, clock_rate: float,
                 spin_ns: int, stop: threading.Event,
                 log: Callable[[str], None] = lambda line: None) -> None:
        self._bags = bags
        self._conns = conns
        self.start, self._stop_at = window
        self.clock = clock
        self._publish = publish
        self._publish_clock = publish_clock
        self._clock_rate = clock_rate
        self.spin_ns = spin_ns
        self._stop = stop
        self._log = log
        self._wake = threading.Event()
        self._seek_to: int | None = None
        self._prefetch: Prefetch[tuple[int, Message]] | None = None
        self._next_clock = time.monotonic_ns()
        self._burst_lock = threading.Lock()
        self._burst_left = 0
        self._burst_done = 0
        self._burst_event = threading.Event()

    def wake(self) -> None:
        """Make a waiting playback look at the clock, the stop and a seek again."""
        self._wake.set()

    def seek(self, stamp: int) -> None:
        """Go on playing from bag time ``stamp`` (ns; at least the window's first)."""
        self._seek_to = stamp
        self._wake.set()

    def play_once(self) -> None:
        """Play the window once (from a seek's time on after one)."""
        position = self.start
        self.clock.restart(position)
        self._next_clock = time.monotonic_ns()
        if not any(self._conns):
            return
        while True:
            seek = None
            stream = self._stream(position)
            try:
                for index, (conn, stamp, data) in stream:
                    outcome = self._sleep_until(stamp)
                    if outcome == STOPPED:
                        return
                    if outcome == SEEK:
                        seek = self._seek_to
                        self._seek_to = None
                        break
                    if self._publish_clock is not None and self._clock_rate == 0:
                        self._publish_clock(stamp)
                    self._publish(index, conn, data)
                    self._count_burst(stamp)
            finally:
                self._prefetch = None
            if seek is None:
                return
            position = max(seek, self.start)
            self.clock.restart(position)  # paused stays paused, at the new time
            self._log(f"seek to {position} ns")

    def _stream(self, start: int) -> Prefetch[tuple[int, Message]]:
        """The messages of every bag from ``start``, merged by time, read ahead while the
        playback waits (:meth:`_sleep_until`)."""
        order = [i for i, conns in enumerate(self._conns) if conns]  # no connections: all
        merged = merge_by_time([self._bags[i].messages(self._conns[i], start, self._stop_at)
                                for i in order])
        self._prefetch = Prefetch(((order[k], m) for k, m in merged), READ_AHEAD)
        return self._prefetch

    def _sleep_until(self, stamp: int) -> str:
        """Wait until bag time ``stamp`` is due, publishing /clock meanwhile: DUE, or STOPPED,
        or SEEK (a seek came in). While paused, a burst makes the next messages due at once."""
        period = int(1e9 / self._clock_rate) if self._clock_rate > 0 else 0
        while not self._stop.is_set():
            self._wake.clear()
            if self._seek_to is not None:
                return SEEK
            due = self.clock.wall_due(stamp)
            if due is None and self._burst_left > 0:
                return DUE
            now = time.monotonic_ns()
            if due is not None and now >= due:
                return DUE
            clock_due = self._publish_clock is not None and period and due is not None
            if due is not None and due - now <= self.spin_ns and not (
                    clock_due and self._next_clock <= due):
                while time.monotonic_ns() < due:
                    pass
                return STOPPED if self._stop.is_set() else DUE
            prefetch = self._prefetch
            if prefetch is not None:  # read ahead while nothing is due
                prefetch.fill(now + int(PAUSED_POLL * 1e9) if due is None
                              else due - PREFETCH_MARGIN_NS)
                now = time.monotonic_ns()
                if due is not None and now >= due:
                    return DUE
            wait = PAUSED_POLL if due is None else (due - now - self.spin_ns) / 1e9
            if clock_due and self._publish_clock is not None:
                if now >= self._next_clock:
                    self._publish_clock(self.clock.bag_now())
                    self._next_clock += period
                    if self._next_clock <= now:
                        self._next_clock = now + period
                wait = min(wait, (self._next_clock - now) / 1e9)
            self._wake.wait(max(wait, 0.0))
        return STOPPED

    def _count_burst(self, stamp: int) -> None:
        """After a publish: one more of a running burst, the paused clock now at ``stamp``."""
        with self._burst_lock:
            if self._burst_left > 0 and self.clock.paused:
                self._burst_left -= 1
                self._burst_done += 1
                self.clock.restart(stamp)
                if self._burst_left == 0:
                    self._burst_event.set()

    def end_burst(self) -> None:
        """Playback over: a burst still waiting gets what was published."""
        with self._burst_lock:
            self._burst_left = 0
            self._burst_event.set()

    def burst(self, count: int) -> int:
        """Publish the next ``count`` messages now, while paused: how many were (fewer at the
        end of the bag; 0 when not paused)."""
        if count <= 0 or not self.clock.paused:
            return 0
        with self._burst_lock:
            self._burst_left, self._burst_done = count, 0
            self._burst_event.clear()
        self._wake.set()
        self._burst_event.wait(BURST_TIMEOUT)
        with self._burst_lock:
            self._burst_left = 0
            return self._burst_done
