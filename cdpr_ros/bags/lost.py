"""Messages lost on the way to the recorder, counted from the publishers' sequence numbers.

Every message arrives with its publication sequence number (rmw ``MessageInfo``), 1, 2, 3, ...
per publisher. A jump from ``n`` to ``n + k`` means ``k - 1`` messages of that publisher never
reached the recorder: dropped on the wire (best effort), overwritten in the writer's history
before they were delivered (keep-last), or dropped by the recorder's own full reader queue. A
step back is a new publisher (a restarted node starts again at 1): counting resumes from it.

The message info does not name the publisher, so the sequence numbers of several publishers on
one topic interleave; such a topic is not counted while it has more than one. The count of
publishers is asked for at every irregular number (a gap or a step back: a gap is counted only
with one publisher matched) and told now and then (:meth:`SequenceGaps.publishers`).

This replaces the rmw's message-lost events (``RMW_EVENT_MESSAGE_LOST``): in the Jazzy
rmw_fastrtps, taking that event while the reader delivers a sample-lost status takes two locks
in opposite orders (ros2/rmw_implementation#278), and under a flood the recorder deadlocked:
it stopped recording and never answered SIGINT, leaving its bag unfinished.
"""

from __future__ import annotations

from collections.abc import Callable


class SequenceGaps:
    """Per topic: the messages lost so far (``lost``), from gaps in the sequence numbers."""

    def __init__(self) -> None:
        self.lost: dict[str, int] = {}
        self._last: dict[str, int] = {}
        self._several: set[str] = set()

    def publishers(self, topic: str, count: int) -> None:
        """The topic's matched publishers now: counted with one (or none), not with more."""
        if count > 1:
            self._several.add(topic)
            self._last.pop(topic, None)
        elif topic in self._several:
            self._several.discard(topic)
            self._last.pop(topic, None)  # resynchronise on the next message

    def uncounted(self) -> list[str]:
        """Topics not counted now: more than one publisher."""
        return sorted(self._several)

    def observe(self, topic: str, sequence: int, publishers: Callable[[], int]) -> int:
        """A message with ``sequence`` arrived; returns how many it shows were lost (0 for
        the first, a consecutive one, a new publisher's, or a topic not counted).
        ``publishers()`` gives the topic's matched publishers, asked only at an irregular
        number."""
        if topic in self._several or sequence <= 0:  # 0: the rmw does not number them
            return 0
        last = self._last.get(topic)
        self._last[topic] = sequence
        if last is None or sequence == last + 1:
            return 0
        self.publishers(topic, publishers())
        if topic in self._several or sequence <= last:
            return 0
        gap = sequence - last - 1
        self.lost[topic] = self.lost.get(topic, 0) + gap
        return gap
