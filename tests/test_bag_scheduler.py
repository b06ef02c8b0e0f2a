"""bag_player's playback loop without ROS (cdpr_ros.bags.scheduler) on a real bag: order, never
early, /clock before each message, a burst while paused and a seek."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from rosbags.interfaces import Connection

from cdpr_ros.bags import BagReader, BagWriter, MessageDefinitions, PlaybackClock, TopicSpec
from cdpr_ros.bags.scheduler import PlaybackScheduler

START = 5_000_000_000
STEP = 10_000_000  # 10 ms between messages
N = 20


def write_bag(path: Path) -> list[tuple[int, bytes]]:
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    writer = BagWriter(path)
    writer.add_topic(TopicSpec("/s", "std_msgs/msg/String", text, rihs01))
    sent = []
    for i in range(N):
        raw = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](f"m{i}"),
                                        "std_msgs/msg/String"))
        writer.write("/s", START + i * STEP, raw)
        sent.append((START + i * STEP, raw))
    writer.close()
    return sent


class Player:
    """A scheduler over one bag whose publish records (data, monotonic ns)."""

    def __init__(self, path: Path, paused: bool, clock_rate: float = 100.0) -> None:
        self.bag = BagReader(path)
        self.published: list[tuple[bytes, int]] = []
        self.clocks: list[int] = []
        self.stop = threading.Event()
        self.clock = PlaybackClock(START, 1.0, paused)
        self.scheduler = PlaybackScheduler(
            [self.bag], [self.bag.connections], (START, None), self.clock, self._publish,
            self.clocks.append, clock_rate, 0, self.stop)

    def _publish(self, index: int, conn: Connection, data: bytes) -> None:
        assert index == 0 and conn.topic == "/s"
        self.published.append((data, time.monotonic_ns()))

    def data(self) -> list[bytes]:
        return [data for data, _ in self.published]


def test_plays_in_order_never_early_with_clock_before_each(tmp_path):
    sent = write_bag(tmp_path / "bag")
    player = Player(tmp_path / "bag", paused=False, clock_rate=0.0)
    try:
        player.scheduler.play_once()
    finally:
        player.bag.close()
    assert player.data() == [d for _, d in sent]
    for (stamp, _), (_, wall) in zip(sent, player.published, strict=True):
        due = player.clock.wall_due(stamp)  # the clock ran at rate 1 from the start, unpaused
        assert due is not None and wall >= due, (stamp, wall - (due or 0))
    assert player.clocks == [s for s, _ in sent]  # clock_rate 0: one /clock before each


def test_burst_while_paused_then_seek_and_resume(tmp_path):
    sent = write_bag(tmp_path / "bag")
    player = Player(tmp_path / "bag", paused=True)
    thread = threading.Thread(target=player.scheduler.play_once)
    thread.start()
    try:
        assert player.scheduler.burst(3) == 3
        assert player.data() == [d for _, d in sent[:3]]
        assert player.clock.paused and player.clock.bag_now() == sent[2][0]
        player.scheduler.seek(sent[10][0])
        player.clock.set_paused(False)
        player.scheduler.wake()
        thread.join(timeout=10.0)
        assert not thread.is_alive()
    finally:
        player.stop.set()
        player.scheduler.wake()
        thread.join(timeout=5.0)
        player.bag.close()
    assert player.data() == [d for _, d in sent[:3] + sent[10:]]
    assert player.scheduler.burst(1) == 0  # not paused: nothing to burst
