"""The recorder's write cache (cdpr_ros.bags.cache): order, swap, byte bound, drops, close;
and where its drop counts go (metadata.yaml, cdpr-bag info)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import yaml

from cdpr_ros.bags import BagWriter, MessageDefinitions, TopicSpec, format_summary, summarize
from cdpr_ros.bags.cache import MessageCache


def test_swap_hands_over_the_full_buffer_in_arrival_order() -> None:
    cache = MessageCache(0)
    for i in range(5):
        cache.push("/a" if i % 2 else "/b", i, bytes([i]))
    assert len(cache) == 5 and cache.size == 5
    batch = cache.swap()
    assert batch == [("/b", 0, b"\x00"), ("/a", 1, b"\x01"), ("/b", 2, b"\x02"),
                     ("/a", 3, b"\x03"), ("/b", 4, b"\x04")]
    assert len(cache) == 0 and cache.size == 0
    # what comes while the batch is written goes into the other buffer, not into the batch
    cache.push("/a", 5, b"x")
    assert len(batch) == 5
    second = cache.swap()
    assert second == [("/a", 5, b"x")] and second is not batch
    assert batch == []  # emptied by that swap: handed back to the producers
    assert cache.swap() == []


def test_wait_returns_at_a_message_or_the_timeout() -> None:
    cache = MessageCache(0)
    started = time.monotonic()
    assert not cache.wait(0.05)
    assert time.monotonic() - started >= 0.04
    threading.Timer(0.05, cache.push, ("/a", 1, b"late")).start()
    started = time.monotonic()
    assert cache.wait(5.0)
    assert time.monotonic() - started < 2.0  # woken by the push, not the timeout
    assert cache.wait(0)  # still there until swapped out
    assert cache.swap() == [("/a", 1, b"late")]


def test_byte_bound_drops_and_counts_per_topic() -> None:
    cache = MessageCache(10)
    assert cache.push("/a", 0, b"1234")
    assert cache.push("/b", 1, b"123456")  # 10: exactly the bound
    assert not cache.push("/a", 2, b"1")
    assert not cache.push("/b", 3, b"12")
    assert not cache.push("/a", 4, b"123")
    assert cache.dropped() == {"/a": 2, "/b": 1}
    assert [m[1] for m in cache.swap()] == [0, 1]
    assert cache.push("/a", 5, b"1234567890")  # room again after the swap
    assert cache.dropped() == {"/a": 2, "/b": 1}  # counts are totals, kept across swaps


def test_a_message_larger_than_the_bound_is_taken_into_an_empty_buffer() -> None:
    cache = MessageCache(4)
    assert cache.push("/big", 0, b"x" * 100)
    assert not cache.push("/big", 1, b"y")
    assert cache.swap() == [("/big", 0, b"x" * 100)]
    assert cache.dropped() == {"/big": 1}


def test_negative_bound_is_refused() -> None:
    with pytest.raises(ValueError, match="max_cache_size"):
        MessageCache(-1)


def test_close_drains_everything_and_refuses_more() -> None:
    cache = MessageCache(0)
    for i in range(3):
        cache.push("/a", i, b"m")
    assert not cache.finished
    cache.close()
    assert cache.closed and not cache.finished  # closed, but three are still to swap out
    assert not cache.push("/a", 99, b"late")
    assert cache.dropped() == {}  # refused after the stop: not a drop
    started = time.monotonic()
    assert cache.wait(5.0)
    assert [m[1] for m in cache.swap()] == [0, 1, 2]
    assert cache.finished
    assert cache.wait(5.0)  # closed: returns at once
    assert cache.swap() == []
    assert time.monotonic() - started < 1.0


def test_kick_wakes_a_waiting_consumer_once() -> None:
    cache = MessageCache(0)
    threading.Timer(0.05, cache.kick).start()
    started = time.monotonic()
    assert cache.wait(5.0)
    assert time.monotonic() - started < 2.0
    assert not cache.wait(0.01)  # taken by that wait
    assert cache.swap() == []


def test_close_wakes_a_waiting_consumer() -> None:
    cache = MessageCache(0)
    threading.Timer(0.05, cache.close).start()
    started = time.monotonic()
    assert cache.wait(None)
    assert time.monotonic() - started < 2.0
    assert cache.swap() == []


def test_threads_lose_nothing_and_keep_each_topics_order() -> None:
    """Three producer threads push while a consumer thread swaps and collects, as the
    recorder's callbacks and writer thread do; after close everything pushed came out, in
    push order per topic (each producer is one topic) and in the cache's own order overall."""
    cache = MessageCache(0)
    got: list[tuple[str, int, bytes]] = []
    order: list[tuple[str, int]] = []  # the order of the pushes as the cache took them
    order_lock = threading.Lock()

    def consume() -> None:
        while True:
            cache.wait(0.01)
            got.extend(cache.swap())
            if cache.finished:
                return
            time.sleep(0.001)  # a slow disk: the producers fill the other buffer meanwhile

    def produce(topic: str) -> None:
        for i in range(3000):
            with order_lock:  # the lock only records the order; push takes its own
                assert cache.push(topic, i, f"{topic} {i}".encode())
                order.append((topic, i))

    consumer = threading.Thread(target=consume)
    consumer.start()
    producers = [threading.Thread(target=produce, args=(t,)) for t in ("/a", "/b", "/c")]
    for p in producers:
        p.start()
    for p in producers:
        p.join()
    cache.close()
    consumer.join(timeout=10.0)
    assert not consumer.is_alive()
    assert [(t, s) for t, s, _ in got] == order
    for topic in ("/a", "/b", "/c"):
        assert [s for t, s, _ in got if t == topic] == list(range(3000))
    assert all(d == f"{t} {s}".encode() for t, s, d in got)
    assert cache.dropped() == {}


def test_dropped_counts_reach_metadata_and_info_beside_the_lost_ones(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "b")
    text, rihs01 = MessageDefinitions().get("std_msgs/msg/String")
    writer.add_topic(TopicSpec("/s", "std_msgs/msg/String", text, rihs01))
    writer.write("/s", 1, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00")
    writer.lost["/s"] = 7
    writer.dropped["/s"] = 3
    writer.close()
    custom = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom["dropped_messages"]) == {"/s": 3}
    assert json.loads(custom["lost_messages"]) == {"/s": 7}
    summary = summarize(tmp_path / "b")
    assert summary.dropped == {"/s": 3} and summary.lost == {"/s": 7}
    text = format_summary(summary)
    assert "Lost while recording (gaps in the publishers' sequence numbers): /s 7" in text
    assert "Dropped by the recorder (its write cache was full, max_cache_size): /s 3" in text
