"""bag_recorder and bag_player as real processes over real DDS (isolated domain: conftest.py).

This process publishes or subscribes with rclpy; the bags are checked with rosbags, with the
independent mcap + mcap-ros2-support reader (MCAP) and with plain sqlite3 (sqlite3).
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from _bag_helpers import embedded_typestore, spun_node
from _dds_log import node_lines
from cdpr_msgs.msg import EndEffectorState
from geometry_msgs.msg import Twist
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from bench.recorder import flood_counts
from cdpr_ros.bags import BagReader, BagWriter, MessageDefinitions, TopicSpec, import_message_class
from cdpr_ros.cli import bag as bag_cli

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "rosbag2"
FIXTURE_BAGS = sorted(p.name for p in FIXTURES.iterdir() if p.is_dir()) if FIXTURES.is_dir() \
    else []
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)  # drops nothing
TIMING_P99_NS = 2_000_000
ROUNDS = 60  # recorded rounds of the three topics, 10 ms apart: 180 messages for timing


# ---- helpers ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ros():
    """A node of this process, spun in a background thread."""
    with spun_node("bag_test_peer") as node:
        yield node


@pytest.fixture(scope="module", autouse=True)
def _fixtures_untouched():
    before = sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns)
                    for p in FIXTURES.rglob("*")) if FIXTURES.is_dir() else None
    yield
    if before is not None:
        after = sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns)
                       for p in FIXTURES.rglob("*"))
        assert after == before, "the read-only fixture folder was modified"


def _arg(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return json.dumps(list(value))
    return str(value)


def start(exe: str, env: dict[str, str], params: dict[str, Any],
          params_file: Path | None = None) -> subprocess.Popen[str]:
    args = [str(BIN / exe), "--ros-args"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in params.items():
        args += ["-p", f"{key}:={_arg(value)}"]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 20) -> str:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f"process did not stop on signal {sig}:\n{out}")
    return out


def wait_until(cond: Callable[[], bool], timeout: float, what: str,
               proc: subprocess.Popen[str] | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            log = stop(proc, signal.SIGKILL) if proc is not None else ""
            pytest.fail(f"timed out waiting for {what}\n{log}")
        time.sleep(0.01)


def call_trigger(node, name: str) -> Trigger.Response:
    client = node.create_client(Trigger, name)
    try:
        assert client.wait_for_service(timeout_sec=10.0), f"no service {name}"
        future = client.call_async(Trigger.Request())
        wait_until(future.done, 10.0, f"reply of {name}")
        return future.result()
    finally:
        node.destroy_client(client)


class Sink:
    """Raw subscriptions that keep (sent time, bytes) per topic. The sent time is the
    middleware's source timestamp, taken in the player as it publishes: the player's timing,
    apart from how late this test process (normal scheduler, beside a CPU hog in one CI run)
    takes the sample off the wire, which is no part of the player. Its reception stamp, taken
    by this process's receive thread, once put a p99 of 2.7 ms on a player that kept time."""

    def __init__(self, node, topics: dict[str, type], qos: QoSProfile = DEEP) -> None:
        self.node = node
        self.got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        self.subs = [node.create_subscription(
            cls, topic, lambda raw, info, t=topic: self.got[t].append(
                (info["source_timestamp"], raw)), qos, raw=True)
            for topic, cls in topics.items()]

    def count(self) -> int:
        return sum(len(v) for v in self.got.values())

    def raw(self, topic: str) -> list[bytes]:
        return [r for _, r in self.got[topic]]

    def close(self) -> None:
        for sub in self.subs:
            self.node.destroy_subscription(sub)


def padded(raw: bytes) -> bytes:
    """What a subscriber receives for stored bytes: Fast DDS pads the payload to 4 bytes."""
    return raw + bytes(-len(raw) % 4)


def timing_p99(sink: Sink, expected: dict[str, list[tuple[int, bytes]]], rate: float) -> float:
    """p99 over all messages of |sent time - bag time / rate - their median offset| (ns):
    how far each message is from the bag's schedule, whatever the constant offset."""
    offsets = np.array([r[0] - e[0] / rate for t in expected
                        for r, e in zip(sink.got[t], expected[t], strict=True)])
    return float(np.percentile(np.abs(offsets - np.median(offsets)), 99))


def state(i: int) -> EndEffectorState:
    msg = EndEffectorState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 17 * i
    msg.header.frame_id = "world"
    msg.position.x, msg.position.y, msg.position.z = 0.1 * i, -0.2, 1.5
    msg.velocity.x = 0.01 * i
    if i % 3:  # every third message keeps both arrays empty
        msg.cable_lengths = [1.0 + i, 2.0, 3.0, 4.0 + 1e-9 * i]
        msg.tensions = [10.0 * i] * 4
    return msg


def twist(i: int) -> Twist:
    msg = Twist()
    msg.linear.x, msg.angular.z = 1.2 + i, -0.6 * i
    return msg


def wait_subscribed(pubs: list, proc: subprocess.Popen[str]) -> None:
    wait_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 20.0,
               "the recorder to subscribe", proc)


def finish_publishing() -> None:
    # Not wait_for_all_acked: Fast DDS acks at its 3 s heartbeat. Over loopback the first send
    # arrives; this gives the recorder's executor time to store what it received.
    time.sleep(0.3)


# ---- recorder --------------------------------------------------------------------------------

TOPICS = {"/bagtest/string": String, "/bagtest/twist": Twist, "/bagtest/state": EndEffectorState}


@pytest.fixture(scope="module")
def recorded(ros, tmp_path_factory):
    """An MCAP bag recorded by bag_recorder (params file + overrides) from known messages."""
    env = dict(os.environ)  # conftest.py put the isolated DDS settings there
    out = tmp_path_factory.mktemp("rec") / "mcap_bag"
    proc = start("bag_recorder", env, {"topics": list(TOPICS), "output": out},
                 params_file=REPO / "config" / "bag_recorder.yaml")
    pubs = {t: ros.create_publisher(cls, t, LATCHED if t.endswith("state") else RELIABLE)
            for t, cls in TOPICS.items()}
    sent: dict[str, list[Any]] = {t: [] for t in TOPICS}
    try:
        wait_subscribed(list(pubs.values()), proc)
        t0 = time.time_ns()
        for i in range(ROUNDS):
            for topic, msg in (("/bagtest/string", String(data=f"hello {i}")),
                               ("/bagtest/twist", twist(i)), ("/bagtest/state", state(i))):
                pubs[topic].publish(msg)
                sent[topic].append(msg)
            time.sleep(0.01)
        finish_publishing()
        t1 = time.time_ns()
        log = stop(proc, signal.SIGINT)
    finally:
        for pub in pubs.values():
            ros.destroy_publisher(pub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    return out, sent, (t0, t1), log


def test_recorder_mcap_matches_what_was_published(recorded):
    out, sent, (t0, t1), log = recorded
    assert "wrote" in log and "Traceback" not in log
    assert sorted(p.name for p in out.iterdir()) == ["mcap_bag_0.mcap", "metadata.yaml"]
    with Reader(out) as reader:  # rosbags, decoding only with the stored definitions
        store = embedded_typestore(reader)
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
        for conn, stamp, raw in reader.messages():
            got[conn.topic].append((stamp, raw))
        types = {c.topic: c.msgtype for c in reader.connections}
    for topic, cls in TOPICS.items():
        stamps = [s for s, _ in got[topic]]
        assert stamps == sorted(stamps) and t0 <= stamps[0] and stamps[-1] <= t1
        assert [deserialize_message(r, cls) for _, r in got[topic]] == sent[topic], topic
        for _, raw in got[topic]:  # the wire bytes: rosbags' CDR + Fast DDS's zero padding
            cdr = bytes(store.serialize_cdr(store.deserialize_cdr(raw, types[topic]),
                                            types[topic]))
            assert raw[:len(cdr)] == cdr and not raw[len(cdr):].strip(b"\0")
            assert len(raw) == -(-len(cdr) // 4) * 4
    decoded = [store.deserialize_cdr(r, types["/bagtest/state"]) for _, r in got["/bagtest/state"]]
    assert list(decoded[1].cable_lengths) == [2.0, 2.0, 3.0, 4.0 + 1e-9]
    assert len(decoded[0].tensions) == 0 and decoded[0].header.frame_id == "world"

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (out / "mcap_bag_0.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"std_msgs/msg/String", "geometry_msgs/msg/Twist",
                                "cdpr_msgs/msg/EndEffectorState"}
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        assert b"float64[] cable_lengths" in schemas["cdpr_msgs/msg/EndEffectorState"].data
        qos = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])
               for c in summary.channels.values()}
        assert qos["/bagtest/state"][0]["durability"] == "transient_local"
        assert qos["/bagtest/string"][0]["durability"] == "volatile"
        by_topic: dict[str, list[Any]] = {t: [] for t in TOPICS}
        for _, channel, _, msg in reader.iter_decoded_messages():
            by_topic[channel.topic].append(msg)
    assert [m.data for m in by_topic["/bagtest/string"]] == [f"hello {i}" for i in range(ROUNDS)]
    assert [(m.linear.x, m.angular.z) for m in by_topic["/bagtest/twist"]] == \
        [(t.linear.x, t.angular.z) for t in sent["/bagtest/twist"]]
    assert [(list(m.cable_lengths), list(m.tensions), m.header.stamp.nanosec)
            for m in by_topic["/bagtest/state"]] == \
        [(list(s.cable_lengths), list(s.tensions), s.header.stamp.nanosec)
         for s in sent["/bagtest/state"]]

    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"], meta["message_count"]) == \
        (9, "mcap", 3 * ROUNDS)
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"]
              for t in meta["topics_with_message_count"]}
    assert topics["/bagtest/state"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert topics["/bagtest/state"]["type_description_hash"] == \
        MessageDefinitions().get("cdpr_msgs/msg/EndEffectorState")[1]


def test_recorder_sqlite3_zstd_regex_services(ros, tmp_path, ros_env):
    """regex selection, pause/resume/split services, per-message zstd, stop by SIGTERM."""
    out = tmp_path / "db_bag"
    proc = start("bag_recorder", ros_env, {
        "regex": "/bagtest2/.*", "output": out, "storage": "sqlite3", "compression": "zstd"})
    topics = {"/bagtest2/a": String, "/bagtest2/b": EndEffectorState}
    pubs = {t: ros.create_publisher(cls, t, RELIABLE) for t, cls in topics.items()}
    other = ros.create_publisher(String, "/bagtest_other/x", RELIABLE)
    kept: dict[str, list[Any]] = {t: [] for t in topics}

    def batch(first: int, keep: bool) -> None:
        for i in range(first, first + 5):
            for topic, msg in (("/bagtest2/a", String(data=f"a{i}")), ("/bagtest2/b", state(i))):
                pubs[topic].publish(msg)
                if keep:
                    kept[topic].append(msg)
            other.publish(String(data="not recorded"))
        finish_publishing()

    try:
        wait_subscribed(list(pubs.values()), proc)
        batch(0, keep=True)
        assert call_trigger(ros, "/bag_recorder/pause").success
        batch(5, keep=False)
        assert call_trigger(ros, "/bag_recorder/resume").success
        batch(10, keep=True)
        assert "db_bag_0.db3" in call_trigger(ros, "/bag_recorder/split_bagfile").message
        batch(15, keep=True)
        log = stop(proc, signal.SIGTERM)
    finally:
        for pub in [*pubs.values(), other]:
            ros.destroy_publisher(pub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert sorted(p.name for p in out.iterdir()) == ["db_bag_0.db3", "db_bag_1.db3",
                                                     "metadata.yaml"]
    with Reader(out) as reader:
        assert reader.compression_mode == "message" and reader.compression_format == "zstd"
        assert {c.topic for c in reader.connections} == set(topics)
        got: dict[str, list[bytes]] = {t: [] for t in topics}
        for conn, _, raw in reader.messages():
            got[conn.topic].append(raw)
    for topic, cls in topics.items():
        assert [deserialize_message(r, cls) for r in got[topic]] == kept[topic], topic

    from backports import zstd

    rows: list[bytes] = []
    for name, expect in (("db_bag_0.db3", 20), ("db_bag_1.db3", 10)):
        conn = sqlite3.connect(f"file:{out / name}?immutable=1", uri=True)
        try:
            data = conn.execute("SELECT data FROM messages ORDER BY timestamp").fetchall()
            assert len(data) == expect
            rows += [zstd.decompress(d) for (d,) in data]
            defs = dict(conn.execute(
                "SELECT topic_type, encoded_message_definition FROM message_definitions"))
            assert "float64[] cable_lengths" in defs["cdpr_msgs/msg/EndEffectorState"]
        finally:
            conn.close()
    assert sorted(rows) == sorted(got["/bagtest2/a"] + got["/bagtest2/b"])


def test_recorder_excludes_and_repeats_transient_local_topics(ros, tmp_path, ros_env):
    """exclude wins over regex; with repeat_transient_local a latched topic, published once
    before the recording started, is in every split (each split file plays on its own)."""
    out = tmp_path / "tl_bag"
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    mode = ros.create_publisher(String, "/bagtest4/mode", latched)
    data = ros.create_publisher(String, "/bagtest4/data", RELIABLE)
    noisy = ros.create_publisher(String, "/bagtest4/noisy", RELIABLE)
    mode.publish(String(data="auto"))
    proc = start("bag_recorder", ros_env, {
        "regex": "/bagtest4/.*", "exclude": "/bagtest4/nois.*", "output": out,
        "max_bag_duration": 0.5, "repeat_transient_local": True})
    try:
        wait_subscribed([mode, data], proc)
        for i in range(100):  # 2 s: four splits or more
            data.publish(String(data=f"d{i}"))
            noisy.publish(String(data="not recorded"))
            time.sleep(0.02)
        finish_publishing()
        log = stop(proc, signal.SIGINT)
    finally:
        for pub in (mode, data, noisy):
            ros.destroy_publisher(pub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert "/bagtest4/mode [std_msgs/msg/String] (repeated in every split)" in log
    files = sorted(out.glob("*.mcap"))
    assert len(files) >= 3, files
    for path in files:
        with Reader(path) as reader:
            assert {c.topic for c in reader.connections} == {"/bagtest4/mode", "/bagtest4/data"}
            modes = [deserialize_message(raw, String).data
                     for conn, _, raw in reader.messages() if conn.topic == "/bagtest4/mode"]
        assert modes == ["auto"], (path.name, modes)
    with Reader(out) as reader:
        got = [deserialize_message(raw, String).data for conn, _, raw in reader.messages()
               if conn.topic == "/bagtest4/data"]
    assert got == [f"d{i}" for i in range(100)]


# Publishes String "<i> <monotonic send time>" at 50 Hz on /bagtest3/s once the recorder is
# subscribed, for 2.3 s; prints "done <count> <time>" and waits for SIGINT.
KILL_PUBLISHER = """
import signal, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("bagtest_kill_publisher")
pub = node.create_publisher(String, "/bagtest3/s", QoSProfile(
    depth=50, reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() < 1:
    time.sleep(0.01)
count, end = 0, time.monotonic() + 2.3
while time.monotonic() < end:
    pub.publish(String(data=f"{count} {time.monotonic()}"))
    count += 1
    time.sleep(0.02)
print("done", count, time.monotonic(), flush=True)
signal.sigwait([signal.SIGINT])
"""


def test_recorder_kill9_loses_at_most_the_open_split(tmp_path, ros_env):
    """Closed splits survive a kill -9; only the open one (<= max_bag_duration) is lost.

    On a DDS domain of its own, with its own publisher process: this test process must not
    know the killed participant (Fast DDS would keep it for its 20 s lease, and later nodes
    taking its ports got no data from here, seen in about one run in four).
    """
    split_s = 0.5
    out = tmp_path / "killed"
    env = {**ros_env, "ROS_DOMAIN_ID": str(int(ros_env["ROS_DOMAIN_ID"]) + 100)}
    proc = start("bag_recorder", env, {"topics": ["/bagtest3/s"], "output": out,
                                       "max_bag_duration": split_s})
    pub = subprocess.Popen([sys.executable, "-c", KILL_PUBLISHER], env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        line = pub.stdout.readline() if pub.stdout else ""
        assert line.startswith("done"), line + stop(pub, signal.SIGKILL) + stop(proc)
        sent, last_sent = int(line.split()[1]), float(line.split()[2])
        time.sleep(0.3)
        proc.kill()
        proc.communicate(timeout=10)
    finally:
        for p in (pub, proc):
            if p.poll() is None:
                stop(p, signal.SIGINT if p is pub else signal.SIGKILL)
    # a kill while a split was being closed can leave that (complete) file unlisted
    assert bag_cli.main(["reindex", str(out)]) == 0
    with BagReader(out) as bag:
        data = [deserialize_message(raw, String).data.split() for _, _, raw in bag.messages()]
    kept = len(data)
    assert [int(i) for i, _ in data] == list(range(kept))  # a gap-free prefix, in order
    files = yaml.safe_load((out / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["relative_file_paths"]
    assert len(files) >= 3
    for name in files:  # each closed split is a standalone, complete MCAP
        with Reader(out / name) as single:
            assert single.message_count > 0
    assert (out / ".active").is_dir()  # where the open split was (unless the kill hit a close)
    # the bound: what is lost (sent after the newest kept message) spans at most
    # max_bag_duration + the 0.1 s idle split check (+ 0.15 s scheduling slack)
    lost_span = last_sent - float(data[-1][1]) if kept < sent else 0.0
    assert lost_span <= split_s + 0.1 + 0.15, (kept, sent, lost_span)


def test_recorder_all_topics_discovers_late_ones_with_sim_time(ros, tmp_path, ros_env):
    """all:=true picks up a topic that appears later (not hidden ones); stamps follow /clock."""
    out = tmp_path / "all"
    proc = start("bag_recorder", ros_env, {"all": True, "output": out, "use_sim_time": True})
    clock = ros.create_publisher(Clock, "/clock", RELIABLE)
    sim = Clock()
    sim.clock.sec, sim.clock.nanosec = 42, 500_000_000
    pubs = []
    try:
        wait_until(lambda: "bag_recorder" in ros.get_node_names(), 20.0, "the recorder", proc)
        time.sleep(0.3)  # the recorder is up and polling; the topics below appear after it
        late = ros.create_publisher(String, "/bagtest4/late", RELIABLE)
        hidden = ros.create_publisher(String, "/bagtest4/_hidden", RELIABLE)
        pubs = [late, hidden]
        wait_subscribed([late, clock], proc)
        for _ in range(15):  # let the recorder's TimeSource take the sim time
            clock.publish(sim)
            time.sleep(0.02)
        for i in range(5):
            clock.publish(sim)
            late.publish(String(data=f"late {i}"))
            hidden.publish(String(data="hidden"))
        finish_publishing()
        assert hidden.get_subscription_count() == 0
        log = stop(proc, signal.SIGINT)
    finally:
        for pub in [*pubs, clock]:
            ros.destroy_publisher(pub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    with BagReader(out) as bag:
        got = [(stamp, deserialize_message(raw, String).data) for conn, stamp, raw
               in bag.messages() if conn.topic == "/bagtest4/late"]
        topics = {c.topic for c in bag.connections}
    with BagReader(out) as bag:
        allm = [(c.topic, st) for c, st, _ in bag.messages()]
    assert got == [(42_500_000_000, f"late {i}") for i in range(5)], (log, allm)
    assert "/clock" in topics and "/bagtest4/_hidden" not in topics


def test_recorder_stamps_messages_before_the_first_clock_with_its_time(ros, tmp_path, ros_env):
    """use_sim_time: what arrives before any /clock waits and takes the first clock's time (it
    was stamped 0 before: a bag starting at 1970 with a 42 s gap)."""
    out = tmp_path / "early"
    proc = start("bag_recorder", ros_env, {"topics": ["/bagtest5/s"], "output": out,
                                           "use_sim_time": True})
    pub = ros.create_publisher(String, "/bagtest5/s", RELIABLE)
    clock = ros.create_publisher(Clock, "/clock", RELIABLE)
    sim = Clock()
    sim.clock.sec = 42
    try:
        wait_subscribed([pub], proc)
        for i in range(3):
            pub.publish(String(data=f"early {i}"))
        time.sleep(0.5)  # stored? no: waiting for a clock
        wait_until(lambda: clock.get_subscription_count() >= 1, 20.0, "the recorder's clock",
                   proc)
        for _ in range(15):
            clock.publish(sim)
            time.sleep(0.02)
        pub.publish(String(data="after"))
        finish_publishing()
        log = stop(proc, signal.SIGINT)
    finally:
        ros.destroy_publisher(pub)
        ros.destroy_publisher(clock)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    with BagReader(out) as bag:
        got = [(stamp, deserialize_message(raw, String).data) for _, stamp, raw in bag.messages()]
    assert got == [(42_000_000_000, f"early {i}") for i in range(3)] + [
        (42_000_000_000, "after")], log
    assert "3 message(s) came before the first /clock" in log


def test_recorder_snapshot_mode_writes_the_last_seconds_on_request(ros, tmp_path, ros_env):
    out = tmp_path / "snap"
    proc = start("bag_recorder", ros_env, {"topics": ["/bagtest6/s"], "output": out,
                                           "snapshot_mode": True, "max_cache_duration": 1.0})
    pub = ros.create_publisher(String, "/bagtest6/s", RELIABLE)
    try:
        wait_subscribed([pub], proc)
        empty = call_trigger(ros, "/bag_recorder/snapshot")
        assert not empty.success and empty.message == "nothing buffered yet"
        for i in range(60):  # 3 s at 20 Hz
            pub.publish(String(data=f"a {i}"))
            time.sleep(0.05)
        finish_publishing()
        first = call_trigger(ros, "/bag_recorder/snapshot")
        for i in range(5):
            pub.publish(String(data=f"b {i}"))
            time.sleep(0.05)
        finish_publishing()
        second = call_trigger(ros, "/bag_recorder/snapshot")
        pub.publish(String(data="never written"))  # no snapshot after it
        finish_publishing()
        log = stop(proc, signal.SIGINT)
    finally:
        ros.destroy_publisher(pub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    assert first.success and second.success, (first, second)
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 2, files  # a split per snapshot, no empty one after the last
    snaps = []
    for f in files:
        with BagReader(f) as bag:
            snaps.append([(stamp, deserialize_message(raw, String).data)
                          for _, stamp, raw in bag.messages()])
    a = [d for _, d in snaps[0]]
    # the last second of the 3 s: ~20 of the 60, the newest last, nothing older than 1 s
    assert a[-1] == "a 59" and 15 <= len(a) <= 25, a
    assert a == [f"a {i}" for i in range(60 - len(a), 60)]
    assert snaps[0][-1][0] - snaps[0][0][0] <= 1_000_000_000
    assert [d for _, d in snaps[1]] == [f"b {i}" for i in range(5)]
    assert "1 buffered message(s) not written" in log
    with BagReader(out) as bag:  # the folder is one bag of both
        assert sum(1 for _ in bag.messages()) == len(a) + 5


def test_recorder_counts_messages_the_middleware_lost(ros, tmp_path, ros_env):
    """A best-effort flood while the recorder is stopped (SIGSTOP): the publisher's sequence
    numbers jump; the count of what never came reaches metadata.yaml, cdpr-bag info and
    /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    out = tmp_path / "lossy"
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    proc = start("bag_recorder", ros_env, {"topics": ["/bagtest7/flood"], "output": out})
    pub = ros.create_publisher(String, "/bagtest7/flood", best_effort)
    diags: list = []
    sub = ros.create_subscription(DiagnosticArray, "/diagnostics", diags.append, DEEP)
    payload = "x" * 4000
    def reported(key: str) -> int:
        for msg in reversed(list(diags)):
            for st in msg.status:
                if st.name == "cdpr/bag_recorder":
                    return int({kv.key: kv.value for kv in st.values}[key])
        return 0

    try:
        wait_subscribed([pub], proc)
        # our writer sees the match before the recorder's reader does: until the recorder has
        # a message of ours it has no sequence number to count a gap from (a fresh-clone CI
        # run under load flooded before that, and the recorder's first message was the one
        # after the flood: nothing lost, as far as it could tell)
        sent_before = 0

        def recorded_one() -> bool:
            nonlocal sent_before
            sent_before += 1
            pub.publish(String(data=f"before {sent_before}"))
            time.sleep(0.01)
            return reported("messages") > 0

        wait_until(recorded_one, 20.0, "the recorder's first message of ours", proc)
        proc.send_signal(signal.SIGSTOP)
        for _ in range(20000):  # ~80 MB: far beyond what a stopped reader's buffers hold
            pub.publish(String(data=payload))
        proc.send_signal(signal.SIGCONT)
        for i in range(50):  # after the gap: the reader sees the sequence numbers jump
            pub.publish(String(data=f"after {i}"))
            time.sleep(0.01)

        wait_until(lambda: reported("lost") > 0, 10.0, "a lost count on /diagnostics", proc)
        log = stop(proc, signal.SIGINT)
    finally:
        ros.destroy_publisher(pub)
        ros.destroy_subscription(sub)
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    level = next(st.level for msg in reversed(diags) for st in msg.status
                 if st.name == "cdpr/bag_recorder")
    assert level == b"\x01"  # WARN
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    lost = json.loads(meta["custom_data"]["lost_messages"])
    assert lost["/bagtest7/flood"] > 0, meta["custom_data"]
    assert "messages lost on /bagtest7/flood" in log
    info = subprocess.run([str(BIN / "cdpr-bag"), "info", str(out)], capture_output=True,
                          text=True, timeout=60)
    assert f"Lost while recording (gaps in the publishers' sequence numbers): /bagtest7/flood " \
           f"{lost['/bagtest7/flood']}" in info.stdout, info.stdout


def test_recorder_records_service_events_and_the_player_replays_them(ros, tmp_path, ros_env):
    """A Trigger service with introspection on (CONTENTS): its request-received and
    response-sent events are recorded with the .srv definition and rosidl's hash, and played
    back on the event topic."""
    from rclpy.qos import qos_profile_services_default
    from rclpy.service_introspection import ServiceIntrospectionState
    from std_srvs.srv import Trigger

    out = tmp_path / "events"
    calls = []

    def serve(req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        calls.append(1)
        resp.success, resp.message = True, f"call {len(calls)}"
        return resp

    service = ros.create_service(Trigger, "/bagtest9/srv", serve)
    service.configure_introspection(ros.get_clock(), qos_profile_services_default,
                                    ServiceIntrospectionState.CONTENTS)
    proc = start("bag_recorder", ros_env, {"services": ["/bagtest9/srv"], "output": out})
    try:
        wait_until(lambda: ros.count_subscribers("/bagtest9/srv/_service_event") >= 1, 20.0,
                   "the recorder on the service's event topic", proc)
        time.sleep(0.5)
        for _ in range(3):
            assert call_trigger(ros, "/bagtest9/srv").success
        finish_publishing()
        log = stop(proc, signal.SIGINT)
    finally:
        ros.destroy_service(service)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    with Reader(out) as reader:
        conns = [c for c in reader.connections if c.topic == "/bagtest9/srv/_service_event"]
        assert len(conns) == 1 and conns[0].msgtype == "std_srvs/srv/Trigger_Event"
        raws = [raw for _, _, raw in reader.messages(conns)]
    text, rihs01 = MessageDefinitions().get("std_srvs/srv/Trigger_Event")
    assert conns[0].msgdef.data == text and conns[0].digest == rihs01
    events = [deserialize_message(bytes(r), Trigger.Event) for r in raws]
    # per call: REQUEST_RECEIVED (1) then RESPONSE_SENT (2), service_msgs/ServiceEventInfo
    assert [e.info.event_type for e in events] == [1, 2] * 3
    assert [e.response[0].message for e in events if e.response] == ["call 1", "call 2", "call 3"]

    sink = Sink(ros, {"/bagtest9/srv/_service_event": Trigger.Event})
    try:
        player = start("bag_player", ros_env, {"bag": out, "wait_for_subscribers": 1})
        wait_until(lambda: sink.count() >= 6, 20.0, "the replayed events", player)
        out_log, _ = player.communicate(timeout=30)
    finally:
        sink.close()
    assert player.returncode == 0, out_log
    assert [deserialize_message(r, Trigger.Event).response[0].message
            for r in sink.raw("/bagtest9/srv/_service_event")
            if deserialize_message(r, Trigger.Event).response] == ["call 1", "call 2", "call 3"]


def test_nodes_with_introspection_put_their_service_calls_in_the_bag(ros, tmp_path, ros_env):
    """trajectory_publisher with service_introspection:=contents, the recorder with
    all_services: a ~/stop call and a parameter set are in the bag as their events."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    out = tmp_path / "calls"
    traj = start("trajectory_publisher", ros_env, {"service_introspection": "contents",
                                                   "running": False})
    proc = start("bag_recorder", ros_env, {"all_services": True, "output": out})
    try:
        wait_until(lambda: ros.count_subscribers("/trajectory_publisher/stop/_service_event")
                   >= 1 and ros.count_subscribers(
                       "/trajectory_publisher/set_parameters/_service_event") >= 1, 30.0,
                   "the recorder on the event topics", proc)
        time.sleep(0.5)
        assert call_trigger(ros, "/trajectory_publisher/stop").success
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="spiral1")
        request = SetParameters.Request(parameters=[ParameterMsg(name="trajectory",
                                                                 value=value)])
        result = call(ros, SetParameters, "/trajectory_publisher/set_parameters", request)
        assert result.results[0].successful, result
        finish_publishing()
        log = stop(proc, signal.SIGINT)
    finally:
        stop(traj)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    with BagReader(out) as bag:
        by_topic: dict[str, list[bytes]] = {}
        for conn, _, raw in bag.messages():
            by_topic.setdefault(conn.topic, []).append(raw)
    stops = [deserialize_message(r, Trigger.Event)
             for r in by_topic["/trajectory_publisher/stop/_service_event"]]
    assert [e.response[0].message for e in stops if e.response] == ["circle (timed) stopped"]
    sets = [deserialize_message(r, SetParameters.Event)
            for r in by_topic["/trajectory_publisher/set_parameters/_service_event"]]
    asked = [e.request[0].parameters[0] for e in sets if e.request]
    assert [(p.name, p.value.string_value) for p in asked] == [("trajectory", "spiral1")]


# ---- player ----------------------------------------------------------------------------------

PLAY_SETTINGS: dict[str, dict[str, float]] = {
    # 16 s long: its first 3 s at rate 1.0 is the timing check on a multi-message fixture
    "sqlite3_humble_sensor_temperature_magfield": {"rate": 1.0, "duration": 3.0},
    "mcap_humble_std_geometry_oneshot": {"rate": 4.0},
    "mcap_humble_sensor_imu_jointstate_oneshot": {"rate": 4.0},
}


def play_and_compare(ros, env, bag_path: Path, settings: dict[str, Any],
                     timing: bool) -> tuple[str, Sink, dict, float]:
    """Replay ``bag_path`` into raw subscribers; per topic the bytes and order must match.
    Returns the log, the received messages, the expected ones and the timing p99 (ns)."""
    rate = float(settings.get("rate", 1.0))
    with BagReader(bag_path) as bag:
        bounds = bag.bounds()
        start_ns = bounds[0] if bounds else 0
        stop_ns = start_ns + int(settings["duration"] * 1e9) if "duration" in settings else None
        playable = {c.topic: import_message_class(c.msgtype) for c in bag.connections}
        playable = {t: cls for t, cls in playable.items() if cls is not None}
        expected: dict[str, list[tuple[int, bytes]]] = {}
        for conn, stamp, raw in bag.messages(start=start_ns, stop=stop_ns):
            if conn.topic in playable:
                expected.setdefault(conn.topic, []).append((stamp, raw))
    # only topics with messages: the empty bag's /rosout would hear the live graph's logs
    sink = Sink(ros, {t: playable[t] for t in expected})
    try:
        total = sum(len(v) for v in expected.values())
        # exit_when_done false: the player stays to resend lost samples until this test has
        # them all (exiting, with its ack wait, is tested below). Nothing to play: it exits.
        # realtime:=true where timing is checked (SCHED_FIFO if permitted, e.g. as root in CI):
        # this 2-core machine is shared with an RL training and other test runs
        proc = start("bag_player", env, {"bag": bag_path, "wait_for_subscribers": 1,
                                         "exit_when_done": total == 0, "realtime": timing,
                                         **settings})
        span = ((stop_ns or (bounds[1] if bounds else 0)) - start_ns) / 1e9 / rate
        if total:
            # a burst's tail samples lost in transport come again at Fast DDS's 3 s heartbeat
            wait_until(lambda: sink.count() >= total, span + 30, f"{total} messages", proc)
            log = stop(proc, signal.SIGINT)
        else:
            log, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "Traceback" not in log, log
        for topic in expected:
            assert sink.raw(topic) == [padded(r) for _, r in expected[topic]], topic
        return log, sink, expected, timing_p99(sink, expected, rate) if timing else 0.0
    finally:
        sink.close()


def timed_play(ros, env, bag_path: Path, settings: dict[str, Any],
               timing: bool) -> tuple[str, Sink, dict]:
    """play_and_compare, asserting timing p99 <= 2 ms (the player's, by the source
    timestamps: :class:`Sink`)."""
    log, sink, expected, p99 = play_and_compare(ros, env, bag_path, settings, timing)
    print(f"{bag_path.name}: timing p99 {p99 / 1e6:.3f} ms")
    assert p99 <= TIMING_P99_NS, f"timing p99 {p99 / 1e6:.2f} ms"
    return log, sink, expected


@pytest.mark.skipif(not FIXTURE_BAGS, reason=f"fixture bags not present at {FIXTURES} (a plain "
                    "clone has none; they live in the workspace's shared/ folder)")
@pytest.mark.parametrize("name", FIXTURE_BAGS)
def test_player_replays_fixture(ros, ros_env, name):
    path = FIXTURES / name
    settings: dict[str, Any] = dict(PLAY_SETTINGS.get(name, {}))
    with BagReader(path) as bag:
        types = {c.msgtype for c in bag.connections}
    unknown = sorted(t for t in types if import_message_class(t) is None)
    if types and set(unknown) == types:  # nothing it can play: asked for (else an error)
        settings["allow_nothing_to_play"] = True
    log, sink, expected = timed_play(ros, ros_env, path, settings, timing=name in PLAY_SETTINGS)
    if unknown:  # test_msgs (not installed here), incl. service event types: skipped, named
        warning = next(line for line in log.splitlines() if "skipping" in line)
        assert "WARN" in warning and all(t in warning for t in unknown), log
    else:
        assert "skipping" not in log
        assert sum(len(v) for v in expected.values()) > 0 or "empty" in name


def test_player_single_mcap_file_without_metadata(ros, ros_env, tmp_path):
    if not FIXTURE_BAGS:
        pytest.skip(f"fixture bags not present at {FIXTURES}")
    timed_play(ros, ros_env, FIXTURES / "mcap_humble_std_geometry_oneshot" / "base_msgs_0.mcap",
               {"rate": 4.0}, timing=True)


def test_record_then_replay_round_trip(ros, ros_env, recorded):
    """Our own bag, back on the wire at rate 1.0: same bytes per topic, timing p99 <= 2 ms."""
    out, sent, _, _ = recorded
    _, sink, _ = timed_play(ros, ros_env, out, {}, timing=True)
    for topic, cls in TOPICS.items():
        assert [deserialize_message(r, cls) for r in sink.raw(topic)] == sent[topic]


def test_player_filter_remap_clock_pause(ros, ros_env, tmp_path):
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    bag = tmp_path / "feat"
    writer = BagWriter(bag)
    for topic in ("/feat/a", "/feat/b"):
        writer.add_topic(TopicSpec(topic, "std_msgs/msg/String", text, rihs01))
    sent = []
    for i in range(10):
        for topic in ("/feat/a", "/feat/b"):
            raw = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](f"{topic}{i}"),
                                            "std_msgs/msg/String"))
            writer.write(topic, 5_000_000_000 + i * 100_000_000, raw)
            if topic == "/feat/a":
                sent.append((5_000_000_000 + i * 100_000_000, raw))
    writer.close()

    sink = Sink(ros, {"/feat/c": String, "/feat/b": String})
    clocks: list[int] = []
    done: list[bool] = []
    subs = [ros.create_subscription(Clock, "/clock", lambda m: clocks.append(
                m.clock.sec * 1_000_000_000 + m.clock.nanosec), DEEP),
            ros.create_subscription(Bool, "/bag_player/play_done", lambda m: done.append(m.data),
                                    LATCHED)]
    proc = start("bag_player", ros_env, {
        "bag": bag, "topics": ["/feat/a"], "remap": ["/feat/a:=/feat/c"], "clock": True,
        "clock_rate": 0.0, "start_paused": True}, params_file=REPO / "config" / "bag_player.yaml")
    try:
        wait_until(lambda: ros.count_publishers("/feat/c") >= 1, 20.0, "the player", proc)
        assert ros.count_publishers("/feat/b") == 0  # filtered out
        time.sleep(0.3)
        assert sink.count() == 0  # start_paused
        assert call_trigger(ros, "/bag_player/resume").success
        wait_until(lambda: sink.count() >= 3, 10.0, "3 messages", proc)
        assert call_trigger(ros, "/bag_player/pause").success
        paused_at = sink.count()
        time.sleep(0.4)
        assert sink.count() <= paused_at + 1 < 10
        assert call_trigger(ros, "/bag_player/resume").success
        log, _ = proc.communicate(timeout=20)
        wait_until(lambda: sink.count() >= 10 and done, 5.0, "all messages")
    finally:
        sink.close()
        for sub in subs:
            ros.destroy_subscription(sub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0, log
    assert sink.raw("/feat/c") == [padded(r) for _, r in sent] and sink.got["/feat/b"] == []
    assert clocks == [s for s, _ in sent]  # clock_rate 0: one /clock before each message
    assert done == [True]


def test_player_offset_duration_loop(ros, ros_env, tmp_path):
    """start_offset/duration cut a window (relative to the first message), loop repeats it."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    bag = tmp_path / "loop"
    writer = BagWriter(bag, storage="sqlite3")
    writer.add_topic(TopicSpec("/loop/s", "std_msgs/msg/String", text, rihs01))
    for i in range(5):  # at 0, 40, ... 160 ms
        writer.write("/loop/s", 7_000_000_000 + i * 40_000_000, bytes(store.serialize_cdr(
            store.types["std_msgs/msg/String"](f"m{i}"), "std_msgs/msg/String")))
    writer.close()
    sink = Sink(ros, {"/loop/s": String})
    proc = start("bag_player", ros_env, {"bag": bag, "start_offset": 0.05, "duration": 0.08,
                                         "loop": True, "wait_for_subscribers": 1})
    try:
        wait_until(lambda: sink.count() >= 7, 20.0, "7 looped messages", proc)
        log = stop(proc, signal.SIGINT)
    finally:
        sink.close()
    assert proc.returncode == 0 and "Traceback" not in log, log
    data = [deserialize_message(r, String).data for r in sink.raw("/loop/s")]
    assert data[:6] == ["m2", "m3"] * 3  # the window [50, 130) ms holds m2 (80) and m3 (120)


def unplayable_bag(path: Path) -> Path:
    """A real bag whose one topic has a type no installed package generates."""
    from rosbags.rosbag2 import Writer

    with Writer(path, version=9) as writer:
        conn = writer.add_connection("/odd", "nope_msgs/msg/Odd", msgdef="int32 a",
                                     rihs01="RIHS01_" + "0" * 64)
        for i in range(3):
            writer.write(conn, 1_000_000_000 + i, b"\x00\x01\x00\x00" + i.to_bytes(4, "little"))
    return path


def test_bad_input_is_one_line_and_exit_1(tmp_path, ros_env):
    (tmp_path / "exists").mkdir()
    (tmp_path / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(500))
    cases = {
        "exists already": ("bag_recorder", {"topics": ["/x"], "output": tmp_path / "exists"}),
        "nothing to record": ("bag_recorder", {"output": tmp_path / "new"}),
        "storage": ("bag_recorder", {"topics": ["/x"], "output": tmp_path / "n2",
                                     "storage": "rosbag1"}),
        "no such bag": ("bag_player", {"bag": tmp_path / "missing"}),
        "cannot read bag": ("bag_player", {"bag": tmp_path / "garbage.mcap"}),
        "remap rule": ("bag_player", {"bag": tmp_path / "garbage.mcap", "remap": ["/a"]}),
        "nothing to play in": ("bag_player", {"bag": unplayable_bag(tmp_path / "unplayable")}),
        "selects none of its topics": ("bag_player", {"bag": tmp_path / "unplayable",
                                                      "topics": ["/elsewhere"]}),
    }
    procs = {what: start(exe, ros_env, params) for what, (exe, params) in cases.items()}
    for what, proc in procs.items():
        out, _ = proc.communicate(timeout=30)
        lines = node_lines(out)
        assert proc.returncode == 1, (what, out)
        assert len(lines) == 1 and what in lines[0] and "error" in lines[0], (what, out)
    assert not (tmp_path / "new").exists() and not (tmp_path / "n2").exists()


# ---- player controls: seek, burst, play_next; several bags; regex, exclude, delay, until -------

def string_bag(path: Path, topics: dict[str, list[int]], storage: str = "mcap",
               max_duration_ns: int = 0) -> dict[str, list[tuple[int, bytes]]]:
    """A bag of std_msgs/String messages at the given stamps per topic ('<topic> <i>' each);
    the (stamp, bytes) written per topic."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    writer = BagWriter(path, storage=storage, max_duration_ns=max_duration_ns)
    for topic in topics:
        writer.add_topic(TopicSpec(topic, "std_msgs/msg/String", text, rihs01))
    written: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    for stamp, topic, i in sorted((s, t, i) for t, stamps in topics.items()
                                  for i, s in enumerate(stamps)):
        raw = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](f"{topic} {i}"),
                                        "std_msgs/msg/String"))
        writer.write(topic, stamp, raw)
        written[topic].append((stamp, raw))
    writer.close()
    return written


def call(node, srv_type, name: str, request) -> Any:
    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=10.0), f"no service {name}"
        future = client.call_async(request)
        wait_until(future.done, 15.0, f"reply of {name}")
        return future.result()
    finally:
        node.destroy_client(client)


def test_player_seek_burst_and_play_next_while_paused(ros, ros_env, tmp_path):
    from cdpr_msgs.srv import Burst, PlayNext, Seek

    t0 = 3_000_000_000
    stamps = [t0 + i * 100_000_000 for i in range(20)]
    string_bag(tmp_path / "ctl", {"/ctl/s": stamps})
    sink = Sink(ros, {"/ctl/s": String})
    proc = start("bag_player", ros_env, {"bag": tmp_path / "ctl", "start_paused": True,
                                         "exit_when_done": False})

    def received() -> list[str]:
        return [deserialize_message(r, String).data for r in sink.raw("/ctl/s")]

    try:
        wait_until(lambda: ros.count_publishers("/ctl/s") >= 1, 20.0, "the player", proc)
        time.sleep(1.0)  # matched both ways
        assert call(ros, PlayNext, "/bag_player/play_next", PlayNext.Request()).success
        wait_until(lambda: len(received()) == 1, 5.0, "the next message", proc)
        assert call(ros, Burst, "/bag_player/burst",
                    Burst.Request(num_messages=3)).actually_burst == 3
        wait_until(lambda: len(received()) == 4, 5.0, "the burst", proc)
        time.sleep(0.5)
        assert len(received()) == 4  # still paused
        seek = Seek.Request()
        seek.time.sec, seek.time.nanosec = divmod(stamps[10], 1_000_000_000)
        assert call(ros, Seek, "/bag_player/seek", seek).success
        assert call(ros, PlayNext, "/bag_player/play_next", PlayNext.Request()).success
        wait_until(lambda: len(received()) == 5, 5.0, "the message at the seek", proc)
        assert call_trigger(ros, "/bag_player/resume").success
        assert not call(ros, PlayNext, "/bag_player/play_next", PlayNext.Request()).success
        wait_until(lambda: len(received()) == 14, 10.0, "the rest", proc)
        # at the end: nothing left to burst
        assert call(ros, Burst, "/bag_player/burst",
                    Burst.Request(num_messages=2)).actually_burst == 0
        log = stop(proc)
    finally:
        sink.close()
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert received() == [f"/ctl/s {i}" for i in (0, 1, 2, 3, *range(10, 20))]
    # resumed after the seek, the rest kept the bag's timing (100 ms apart)
    tail = np.diff([t for t, _ in sink.got["/ctl/s"][5:]]) / 1e6
    assert np.all(np.abs(tail - 100.0) < 20.0), tail


def test_player_merges_bags_by_time_with_regex_exclude_delay_and_until(ros, ros_env, tmp_path):
    t0 = 4_000_000_000
    a = string_bag(tmp_path / "a", {"/mix/a": [t0 + i * 40_000_000 for i in range(10)]})
    b = string_bag(tmp_path / "b.db3", {"/mix/b": [t0 + 20_000_000 + i * 40_000_000
                                                   for i in range(10)],
                                        "/mix/skip": [t0 + 1 + i * 40_000_000
                                                      for i in range(10)],
                                        "/other": [t0 + 2]}, storage="sqlite3")
    until = t0 + 200_000_000  # 5 of /mix/a (0..160 ms), 5 of /mix/b (20..180 ms)
    order: list[tuple[int, str]] = []
    lock = threading.Lock()

    def on(topic: str):
        def got(raw: bytes, info: dict) -> None:
            with lock:
                order.append((info["received_timestamp"], deserialize_message(raw, String).data))
        return ros.create_subscription(String, topic, got, DEEP, raw=True)

    subs = [on(t) for t in ("/mix/a", "/mix/b", "/mix/skip", "/other")]
    proc = start("bag_player", ros_env, {
        "bag": tmp_path / "a", "bags": [str(tmp_path / "b.db3" / "b.db3_0.db3")],
        "regex": "/mix/.*", "exclude": ".*/skip", "playback_until_nsec": until,
        "delay": 1.5, "wait_for_subscribers": 1, "exit_when_done": False})
    try:
        wait_until(lambda: ros.count_publishers("/mix/b") >= 1, 20.0, "the player", proc)
        seen = time.monotonic()
        assert ros.count_publishers("/mix/skip") == 0 and ros.count_publishers("/other") == 0
        wait_until(lambda: len(order) >= 10, 20.0, "10 messages", proc)
        first = time.monotonic()  # a bound: the first came before this
        time.sleep(0.5)
        log = stop(proc)
    finally:
        for sub in subs:
            ros.destroy_subscription(sub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert first - seen >= 1.5 - 0.3  # delay 1.5 s (+ the 0.5 s match grace) before anything
    data = [d for _, d in sorted(order)]
    expected = [d for _, d in sorted(
        [(s, f"/mix/a {i}") for i, (s, _) in enumerate(a["/mix/a"]) if s < until]
        + [(s, f"/mix/b {i}") for i, (s, _) in enumerate(b["/mix/b"]) if s < until])]
    assert data == expected  # interleaved by bag time, up to playback_until, nothing excluded
    gaps = np.diff(sorted(t for t, _ in order)) / 1e6
    assert np.all(np.abs(gaps - 20.0) < 10.0), gaps  # 20 ms apart, as merged


def test_play_done_reaches_a_subscriber_that_comes_after_an_empty_bag_ended(ros, ros_env,
                                                                          tmp_path):
    """exit_when_done (the default): an empty bag ends at once; play_done (latched) still
    reaches a subscriber that comes after that, within ack_timeout, before the player exits."""
    string_bag(tmp_path / "empty", {"/empty/s": []})
    proc = start("bag_player", ros_env, {"bag": tmp_path / "empty", "ack_timeout": 5.0})
    done: list[bool] = []
    try:
        wait_until(lambda: ros.count_publishers("/bag_player/play_done") >= 1, 20.0,
                   "the player", proc)
        time.sleep(0.5)  # the (empty) playback is over by now
        sub = ros.create_subscription(Bool, "/bag_player/play_done",
                                      lambda m: done.append(m.data), LATCHED)
        wait_until(lambda: bool(done), 10.0, "play_done from the latched publisher", proc)
        ros.destroy_subscription(sub)
        log, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert done == [True], log
    assert proc.returncode == 0, log


@pytest.mark.skipif(not FIXTURE_BAGS, reason=f"fixture bags not present at {FIXTURES}")
def test_player_merges_two_fixture_bags_of_both_storages(ros, ros_env):
    """The same recording as sqlite3 (rosbag2) and as MCAP (the mcap CLI), played together:
    every message of the chosen topic from both, in bag-time order; the excluded topic not."""
    bags = [FIXTURES / "sqlite3_split_5files_std_string", FIXTURES / "mcap_split_5files_std_string"]
    expected = []
    for index, path in enumerate(bags):
        with BagReader(path) as bag:
            expected += [(stamp, index, raw) for conn, stamp, raw in bag.messages()
                         if conn.topic == "AAA"]
    expected.sort(key=lambda m: (m[0], m[1]))  # by time; a tie: the earlier bag first
    sink = Sink(ros, {"/AAA": String, "/BBB": String})
    try:
        proc = start("bag_player", ros_env, {
            "bag": bags[0], "bags": [str(bags[1])], "regex": "/AAA|/BBB", "exclude": "/BBB",
            "wait_for_subscribers": 1, "exit_when_done": False})
        wait_until(lambda: sink.count() >= len(expected), 60.0, f"{len(expected)} messages",
                   proc)
        time.sleep(0.3)
        log = stop(proc)
    finally:
        sink.close()
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert len(expected) == 2 * 804
    assert sink.raw("/AAA") == [padded(raw) for _, _, raw in expected]
    assert sink.got["/BBB"] == []


def test_recorder_stops_cleanly_in_the_middle_of_a_flood(tmp_path, ros_env):
    """Two processes flood a reliable keep-last topic at 20 k msg/s each, far more than the
    recorder takes, so samples are lost all along; SIGINT in the middle of it. The recorder
    stops within the bound and leaves a finished bag. With the rmw's message-lost event
    subscribed (before cdpr_ros.bags.lost) it deadlocked in that event's take (both locks of
    ros2/rmw_implementation#278) and never stopped."""
    out = tmp_path / "flooded"
    proc = start("bag_recorder", ros_env, {"topics": ["/bench/flood"], "output": out})
    floods = [subprocess.Popen([sys.executable, "-m", "bench.recorder", "publish", "--rate",
                                "20000", "--duration", "8", "--name", f"p{i}"], cwd=REPO,
                               env=ros_env, stdout=subprocess.PIPE, text=True)
              for i in range(2)]
    try:
        # each flood publisher starts once the recorder has subscribed, and runs 8 s
        time.sleep(6.0)
        assert all(f.poll() is None for f in floods), "the floods ended before the stop"
        log = stop(proc, signal.SIGINT, timeout=15)
    finally:
        for flood in floods:
            flood.kill()
            flood.communicate()
    assert proc.returncode == 0, log[-3000:]
    assert not (out / ".active").exists(), log[-3000:]
    # the recorder took the flood of each publisher until the stop, as many messages as this
    # machine lets it (a fixed count, > 1000, read 927 on a loaded 2-core machine)
    assert set(flood_counts(out)) == {"p0", "p1"}, log[-3000:]
