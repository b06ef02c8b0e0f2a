"""The recorder's snapshot mode (as ``ros2 bag record --snapshot-mode``): messages kept in
memory, the newest ``max_duration_ns`` of them (and at most ``max_bytes``), written only when
a snapshot is asked for."""

from __future__ import annotations

from collections import deque


class SnapshotBuffer:
    """A ring buffer of ``(topic, stamp ns, bytes)`` in arrival order: appending drops the
    oldest while it is more than ``max_duration_ns`` before the newest stamp or the data
    exceeds ``max_bytes`` (0: no limit; the newest message always stays). O(1) per message,
    amortised."""

    def __init__(self, max_duration_ns: int, max_bytes: int = 0) -> None:
        if max_duration_ns <= 0:
            raise ValueError(f"max_cache_duration must be positive, got {max_duration_ns} ns")
        self.max_duration_ns = int(max_duration_ns)
        self.max_bytes = max(0, int(max_bytes))
        self._items: deque[tuple[str, int, bytes]] = deque()
        self.bytes = 0
        self.dropped = 0  # messages that aged or were pushed out before a snapshot
        self._newest: int | None = None

    def __len__(self) -> int:
        return len(self._items)

    def append(self, topic: str, stamp: int, data: bytes) -> None:
        self._items.append((topic, stamp, data))
        self.bytes += len(data)
        self._newest = stamp if self._newest is None else max(self._newest, stamp)
        while self._items and (
                self._items[0][1] < self._newest - self.max_duration_ns
                or (self.max_bytes and self.bytes > self.max_bytes and len(self._items) > 1)):
            _, _, old = self._items.popleft()
            self.bytes -= len(old)
            self.dropped += 1

    def take(self) -> list[tuple[str, int, bytes]]:
        """Everything buffered, oldest first; the buffer is empty after."""
        items = list(self._items)
        self._items.clear()
        self.bytes = 0
        return items
