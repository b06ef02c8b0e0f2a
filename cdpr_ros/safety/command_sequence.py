"""Commands missing or repeated on the way to the robot, from the publisher's sequence numbers.

Every message arrives with its publication sequence number and its source timestamp (rmw
``MessageInfo``): 1, 2, 3, ... per publisher, stamped when it was published. With one
publisher on the command topic (a controller, or the command arbiter in front of several):

* ``n`` then ``n + k``, k > 1: ``k - 1`` commands never arrived (**missing**);
* a number not above the last one, with a source timestamp not after the last one's: the same
  sample again (**duplicate**);
* a number not above the last one, published later than the last one: a new publisher (a
  restarted controller numbers from 1 again; its first commands may have gone out before the
  robot's reader matched it): counting starts again from it (**restart**). Commands of a
  restarted publisher that never arrived are counted missing if its first number heard is
  above the last one of the old publisher (the two cannot be told apart), else not.

So a count of commands received is checked against what was sent by construction, in one
process, without asking the sender. With more than one publisher matched, their numbers
interleave (the info does not name the publisher): those commands are **uncounted**, and the
robot says so. The count of publishers is asked for at every irregular number and told now and
then (:meth:`CommandSequence.publishers`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class SequenceCounts:
    """Cumulative counts of the commands seen (each received command is in exactly one of
    ``counted``, ``uncounted``; ``counted`` includes the duplicates)."""

    counted: int = 0
    uncounted: int = 0
    missing: int = 0
    duplicates: int = 0
    restarts: int = 0


class CommandSequence:
    """Classifies each arriving command by its (sequence number, source timestamp)."""

    def __init__(self) -> None:
        self.counts = SequenceCounts()
        self._last: tuple[int, int] | None = None  # (sequence, source ns) of the last counted
        self._several = False

    def publishers(self, count: int) -> None:
        """The topic's matched publishers now: counted with one (or none), not with more."""
        several = count > 1
        if several != self._several:
            self._last = None  # resynchronise on the next command
        self._several = several

    def observe(self, sequence: int, source_ns: int, publishers: Callable[[], int]) -> str:
        """A command arrived: 'first', 'next', 'missing', 'duplicate', 'restart' or
        'uncounted' (several publishers, or an rmw that numbers nothing: sequence 0).
        ``publishers()`` gives the matched publishers, asked only at an irregular number."""
        counts = self.counts
        if self._several or sequence <= 0:
            counts.uncounted += 1
            return "uncounted"
        last, self._last = self._last, (sequence, source_ns)
        if last is None:
            counts.counted += 1
            return "first"
        if sequence == last[0] + 1:
            counts.counted += 1
            return "next"
        self.publishers(publishers())
        if self._several:
            counts.uncounted += 1
            return "uncounted"
        counts.counted += 1
        if sequence > last[0]:
            counts.missing += sequence - last[0] - 1
            return "missing"
        if source_ns <= last[1]:
            self._last = last  # a repeat of what was seen: the last one stays the newest
            counts.duplicates += 1
            return "duplicate"
        counts.restarts += 1
        return "restart"
