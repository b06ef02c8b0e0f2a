"""bag_recorder's writer thread (issue #25): the subscription callbacks never wait on the disk.

The real bag_recorder process records a burst over real DDS while its disk is slow: every
fsync of that process takes SLOW_FSYNC_S more (a sitecustomize on its PYTHONPATH wraps
os.fsync; the real fsync still runs; nothing of ROS is replaced). The recorder puts its open
split on disk every flush_period (0.5 s). Done in the subscription callback (the recorder
before its writer thread), each of those waits blocks the executor for SLOW_FSYNC_S, while
RATE * SLOW_FSYNC_S messages arrive, more than the recording subscription's keep-last depth
(1000): the oldest are overwritten before they are taken, the sequence numbers jump, and the
bag misses them. With the writer thread the callbacks only fill the cache: the bag holds the
whole burst, in order, after a SIGINT stop, and /diagnostics says lost 0 and dropped 0.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from cdpr_ros.bags import BagReader
from cdpr_ros.nodes.bag_recorder import SUBSCRIPTION_DEPTH
from cdpr_ros.orchestration.graph import NodeProcess, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TOPIC = "/writer_thread/burst"
RATE = 5000.0  # msg/s: a quarter of what the recorder alone sustains (results/recorder.md)
BURST = 15000  # 3 s of it
SLOW_FSYNC_S = 0.5
PAYLOAD = "x" * 200
SLOW_DISK = f'''\
import os
import sys
import time

_fsync = os.fsync


def _slow_fsync(fd):
    time.sleep({SLOW_FSYNC_S})
    _fsync(fd)


os.fsync = _slow_fsync
print("slow disk: every fsync takes {SLOW_FSYNC_S} s more", file=sys.stderr, flush=True)
'''


def diagnostics(bucket: list) -> list[dict[str, str]]:
    """The recorder's /diagnostics values, oldest first."""
    return [{kv.key: kv.value for kv in st.values} for _, msg in list(bucket)
            for st in msg.status if st.name == "cdpr/bag_recorder"]


def test_a_slow_disk_does_not_stall_the_callbacks(graph: Any, client: Any,
                                                  tmp_path: Path) -> None:
    assert RATE * SLOW_FSYNC_S > 2 * SUBSCRIPTION_DEPTH  # what one stall would overwrite
    slow = tmp_path / "slow_disk"
    slow.mkdir()
    (slow / "sitecustomize.py").write_text(SLOW_DISK)
    env = dict(graph.env)
    env["PYTHONPATH"] = ":".join(p for p in (str(slow), env.get("PYTHONPATH", "")) if p)
    out = tmp_path / "burst"
    recorder = graph.add(NodeProcess("bag_recorder", env=env, log_dir=graph.log_dir, params={
        "topics": [TOPIC], "output": str(out)}))
    diags = client.collect(DiagnosticArray, "/diagnostics",
                           QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    # reliable, a history as deep as the burst: the publisher itself drops nothing
    pub = client.publisher(String, TOPIC, QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=BURST + 1000,
        reliability=ReliabilityPolicy.RELIABLE))
    wait_until(lambda: pub.get_subscription_count() >= 1, 30.0, "the recorder to subscribe",
               graph)
    # until the recorder has one of ours, its reader may not have matched our writer yet
    warmups = 0

    def recorded_one() -> bool:
        nonlocal warmups
        pub.publish(String(data=f"warmup {warmups}"))
        warmups += 1
        time.sleep(0.02)
        return any(int(d.get("messages", "0")) > 0 for d in diagnostics(diags))

    wait_until(recorded_one, 30.0, "the recorder's first message", graph)
    start = time.perf_counter()
    for i in range(BURST):  # at RATE, in 2 ms batches
        while i >= (time.perf_counter() - start) * RATE:
            time.sleep(0.002)
        pub.publish(String(data=f"{i} {PAYLOAD}"))
    achieved = BURST / (time.perf_counter() - start)

    def settled() -> bool:  # two reports in a row that count the same, with nothing cached
        values = diagnostics(diags)
        return len(values) >= 2 and values[-1].get("messages") == values[-2].get("messages") \
            and values[-1].get("cache_messages", "0") == "0" \
            and int(values[-1].get("messages", "0")) >= BURST // 2
    wait_until(settled, 30.0, "the recorder to have written what it took", graph)
    last = diagnostics(diags)[-1]
    code = recorder.stop(timeout=30.0)
    log = recorder.log()
    assert code == 0, log[-3000:]
    assert "slow disk: every fsync takes" in log, log[-3000:]  # the slow disk was in place

    with BagReader(out) as bag:
        data = [deserialize_message(raw, String).data for _, _, raw in bag.messages()]
    burst = [d.split(" ", 1)[0] for d in data if not d.startswith("warmup")]
    missing = BURST - len(burst)
    assert burst == [str(i) for i in range(BURST)], (
        f"{missing} of the burst's {BURST} messages (published at {achieved:.0f} msg/s) are "
        f"not in the bag in order; diagnostics: {last}")
    got_warmups = [int(d.split()[1]) for d in data if d.startswith("warmup")]
    assert got_warmups == list(range(warmups - len(got_warmups), warmups))  # a gapless tail
    assert data[-BURST:] == [f"{i} {PAYLOAD}" for i in range(BURST)]  # after the warm-ups
    assert last["lost"] == "0" and last.get("dropped") == "0", last
    assert int(last["messages"]) == len(data), last
