"""CommandSequence: commands missing, repeated or from a restarted publisher, told apart by the
publisher's sequence numbers and source timestamps (issue #22: a count of lost commands that
can go negative proves nothing). Planted losses, duplicates and restarts."""

from __future__ import annotations

from cdpr_ros.safety.command_sequence import CommandSequence, SequenceCounts


def feed(seq: CommandSequence, numbers: list[tuple[int, int]], publishers: int = 1) -> list[str]:
    return [seq.observe(n, ns, lambda: publishers) for n, ns in numbers]


def test_a_clean_stream_counts_every_command_and_nothing_else():
    seq = CommandSequence()
    kinds = feed(seq, [(n, 1000 * n) for n in range(1, 101)])
    assert kinds == ["first"] + ["next"] * 99
    assert seq.counts == SequenceCounts(counted=100)


def test_a_planted_loss_is_counted_exactly():
    seq = CommandSequence()
    numbers = [n for n in range(1, 51) if n not in (7, 20, 21, 22)]
    kinds = feed(seq, [(n, 1000 * n) for n in numbers])
    assert kinds.count("missing") == 2
    assert seq.counts == SequenceCounts(counted=46, missing=4)


def test_a_planted_duplicate_is_a_duplicate_not_a_restart_and_not_a_loss():
    seq = CommandSequence()
    numbers = [(1, 10), (2, 20), (3, 30), (3, 30), (4, 40), (2, 20), (5, 50)]
    kinds = feed(seq, numbers)
    assert kinds == ["first", "next", "next", "duplicate", "next", "duplicate", "next"]
    assert seq.counts == SequenceCounts(counted=7, duplicates=2)


def test_a_restarted_publisher_starts_a_new_count_even_if_its_first_commands_were_lost():
    seq = CommandSequence()
    kinds = feed(seq, [(1, 10), (2, 20), (3, 30), (4, 1000), (5, 1010), (6, 1020)])
    kinds += feed(seq, [(1, 2000), (2, 2010), (3, 2020)])  # restarted: from its first
    kinds += feed(seq, [(2, 3000), (3, 3010)])  # restarted again, its first one never matched
    assert kinds == ["first"] + ["next"] * 5 + ["restart", "next", "next", "restart", "next"]
    assert seq.counts == SequenceCounts(counted=11, restarts=2)
    # one that restarts and runs past the old numbers before it is heard: its unheard commands
    # were sent and never arrived, so they are missing
    assert feed(seq, [(9, 4000)]) == ["missing"]
    assert seq.counts.missing == 5


def test_several_publishers_are_uncounted_and_counting_resumes_with_one():
    seq = CommandSequence()
    feed(seq, [(1, 10), (2, 20)])
    assert feed(seq, [(1, 25)], publishers=2) == ["uncounted"]  # a second one appeared
    assert feed(seq, [(3, 30), (2, 35)], publishers=2) == ["uncounted", "uncounted"]
    seq.publishers(1)  # told: the other one is gone
    assert feed(seq, [(9, 90), (10, 100)]) == ["first", "next"]
    assert seq.counts == SequenceCounts(counted=4, uncounted=3)


def test_an_rmw_that_numbers_nothing_is_uncounted():
    seq = CommandSequence()
    assert feed(seq, [(0, 10), (0, 20)]) == ["uncounted", "uncounted"]
    assert seq.counts == SequenceCounts(uncounted=2)
