"""The recorder's write cache (as rosbag2's ``MessageCache``): double-buffered, bounded in bytes.

The subscription callbacks (producers) only `push` ``(topic, stamp ns, bytes)`` into the
primary buffer, under a lock held for an append; they never wait on the disk. The writer
thread (the one consumer) `wait`s for messages, then calls `swap`: it exchanges the primary
buffer with the secondary one and writes the secondary, a batch, while the callbacks fill the
other. The secondary is the consumer's until its next `swap` (which empties it and hands it
back to the producers). Arrival order is kept, per topic and overall.

``max_bytes`` bounds the message data of each buffer (0: no bound), so at worst about twice it
is held (as rosbag2's ``--max-cache-size``). A message that does not fit in the primary buffer
is dropped and counted per topic in ``dropped``: dropped by the recorder because its disk
lagged, not lost by the middleware (cdpr_ros.bags.lost counts those). A message alone in an
empty buffer is always taken, however large, or it could never be recorded.
"""

from __future__ import annotations

import threading


class MessageCache:
    """A bounded double buffer of ``(topic, stamp ns, bytes)``: `push` by the callbacks,
    `swap` by the writer thread, `close` to stop (what was pushed is still swapped out)."""

    def __init__(self, max_bytes: int) -> None:
        if max_bytes < 0:
            raise ValueError(f"max_cache_size must be >= 0 bytes, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._cond = threading.Condition(threading.Lock())
        self._primary: list[tuple[str, int, bytes]] = []
        self._secondary: list[tuple[str, int, bytes]] = []
        self._bytes = 0  # message data in the primary buffer
        self._dropped: dict[str, int] = {}
        self._closed = False
        self._kicked = False

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def finished(self) -> bool:
        """Closed and nothing left to swap out: everything pushed has been handed over."""
        with self._cond:
            return self._closed and not self._primary

    @property
    def size(self) -> int:
        """Message data waiting in the primary buffer."""
        return self._bytes

    def __len__(self) -> int:
        """Messages waiting in the primary buffer."""
        return len(self._primary)

    def push(self, topic: str, stamp: int, data: bytes) -> bool:
        """Append one message; False if it was dropped (the buffer is full: counted in
        ``dropped``) or the cache is closed (recording has stopped: not counted)."""
        with self._cond:
            if self._closed:
                return False
            if self.max_bytes and self._primary and self._bytes + len(data) > self.max_bytes:
                self._dropped[topic] = self._dropped.get(topic, 0) + 1
                return False
            self._primary.append((topic, stamp, data))
            self._bytes += len(data)
            self._cond.notify()
            return True

    def wait(self, timeout: float | None = None) -> bool:
        """Wait up to ``timeout`` s (None: no limit) for a message, `close` or `kick`; whether
        one came before the timeout."""
        with self._cond:
            came = self._cond.wait_for(
                lambda: bool(self._primary) or self._closed or self._kicked, timeout)
            self._kicked = False
            return came

    def kick(self) -> None:
        """End the consumer's `wait` now (it has something else to do: the recorder's
        service requests)."""
        with self._cond:
            self._kicked = True
            self._cond.notify_all()

    def swap(self) -> list[tuple[str, int, bytes]]:
        """Exchange the buffers; returns the full one, oldest first (empty if nothing came;
        empty and `closed`: all done). The list is the caller's until the next `swap`, which
        empties it: one consumer at a time (the recorder holds its disk lock around both)."""
        with self._cond:
            self._secondary.clear()
            self._primary, self._secondary = self._secondary, self._primary
            self._bytes = 0
            return self._secondary

    def close(self) -> None:
        """Refuse messages from now on and wake the consumer: it swaps out what is left."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def dropped(self) -> dict[str, int]:
        """A copy of the count of messages dropped so far, per topic."""
        with self._cond:
            return dict(self._dropped)
