"""Bags that survive a crash (issue #22): a bag_recorder killed with kill -9 while it records a
real publisher over real DDS, then `cdpr-bag recover`; and a simulated power cut (the split it
left, cut at random byte offsets, fixed seeds) salvaged file by file.

At most 1 s of messages may be lost, counted per topic against the publisher's own record of
what it sent and when. Checked with our BagReader, `cdpr-bag info`, bag_player, and readers
independent of rosbags: the mcap + mcap-ros2-support reader (MCAP), plain sqlite3 (sqlite3).
"""

from __future__ import annotations

import io
import json
import os
import random
import shutil
import signal
import sqlite3
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import rclpy
import yaml
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import String

from cdpr_ros.bags import BagError, BagReader, BagWriter, MessageDefinitions, TopicSpec
from cdpr_ros.bags.recover import recover_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIN = Path(__file__).resolve().parents[1] / ".venv" / "bin"
RATES = {"/crash/fast": 200.0, "/crash/slow": 3.0}  # Hz
PUBLISH_S = 4.5  # the publisher's run, from its first message
KILL_AT_S = 3.0  # the recorder is killed this long after the first message: in its 2nd split
SPLIT_S = 1.5  # max_bag_duration
MAX_LOSS_S = 1.0  # the requirement: a kill -9 or power cut loses at most this much
CUT_SEEDS = range(8)

# Publishes String "<seq> <monotonic send time>" on each topic of RATES once the recorder is
# subscribed to all, for PUBLISH_S; writes "started <time>" to argv[1] at the first message and
# its record {topic: [send time of seq 0, 1, ...]} to argv[2] at the end.
PUBLISHER = f"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rates = {RATES!r}
rclpy.init()
node = rclpy.create_node("crash_publisher")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
pubs = {{t: node.create_publisher(String, t, qos) for t in rates}}
while any(p.get_subscription_count() < 1 for p in pubs.values()):
    time.sleep(0.01)
start = time.monotonic()
open(sys.argv[1], "w").write(f"started {{start}}")
sent = {{t: [] for t in rates}}
while (now := time.monotonic()) < start + {PUBLISH_S}:
    for topic, rate in rates.items():
        if now >= start + len(sent[topic]) / rate:
            sent[topic].append(time.monotonic())
            pubs[topic].publish(String(data=f"{{len(sent[topic]) - 1}} {{sent[topic][-1]}}"))
    time.sleep(0.002)
open(sys.argv[2], "w").write(json.dumps(sent))
"""


@dataclass(frozen=True)
class Crash:
    storage: str
    out: Path  # the bag folder, recovered
    left: Path  # a copy of the split the kill left under .active/ (before recover)
    sent: dict[str, list[float]]  # the publisher's record: send time of each seq, per topic
    killed_at: float  # monotonic time of the kill
    env: dict[str, str]
    recover_log: str


def _wait_for(path: Path, timeout: float, procs: list[subprocess.Popen[str]]) -> str:
    deadline = time.monotonic() + timeout
    while not path.exists() or not path.read_text():
        if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
            logs = []
            for p in procs:
                if p.poll() is None:
                    p.kill()
                logs.append(p.communicate()[0])
            pytest.fail(f"no {path.name} after {timeout} s:\n" + "\n".join(logs))
        time.sleep(0.01)
    return path.read_text()


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def crashed(request, tmp_path_factory, _ros_isolation) -> Crash:
    """Record both topics, kill -9 the recorder in its second split, let the publisher finish,
    keep a copy of what .active/ holds, run `cdpr-bag recover` on the folder.

    On a DDS domain of its own (as test_bag_nodes' kill test): nothing of this test process
    may know the killed participant, which Fast DDS would keep for its 20 s lease."""
    storage = request.param
    tmp = tmp_path_factory.mktemp(f"crash_{storage}")
    out = tmp / "bag"
    env = {**os.environ, **_ros_isolation,
           "ROS_DOMAIN_ID": str(int(_ros_isolation["ROS_DOMAIN_ID"]) + 110 + (storage == "mcap"))}
    rec = subprocess.Popen(
        [str(BIN / "bag_recorder"), "--ros-args", "-p", f"topics:={json.dumps(list(RATES))}",
         "-p", f"output:={out}", "-p", f"storage:={storage}", "-p",
         f"max_bag_duration:={SPLIT_S}"], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(tmp / "started"),
                            str(tmp / "sent.json")], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        started = float(_wait_for(tmp / "started", 60.0, [rec, pub]).split()[1])
        time.sleep(max(0.0, started + KILL_AT_S - time.monotonic()))
        killed_at = time.monotonic()
        rec.send_signal(signal.SIGKILL)
        rec_log = rec.communicate(timeout=10)[0]
        sent = json.loads(_wait_for(tmp / "sent.json", PUBLISH_S + 30.0, [pub]))
        pub.communicate(timeout=10)
    finally:
        for p in (rec, pub):
            if p.poll() is None:
                p.kill()
                p.communicate()
    splits = [p for p in (out / ".active").iterdir() if p.is_dir()]
    assert len(splits) == 1, (splits, rec_log)
    left = tmp / "left"
    shutil.copytree(splits[0], left)
    done = subprocess.run([str(BIN / "cdpr-bag"), "recover", str(out)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    return Crash(storage, out, left, sent, killed_at, env, done.stdout)


def _seqs(raws: list[bytes]) -> list[int]:
    return [int(deserialize_message(r, String).data.split()[0]) for r in raws]


def test_kill9_then_recover_loses_at_most_a_second_per_topic(crashed):
    out = crashed.out
    assert not (out / ".active").exists(), crashed.recover_log
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = info["relative_file_paths"]
    suffix = ".mcap" if crashed.storage == "mcap" else ".db3"
    assert files == [f"bag_0{suffix}", f"bag_1{suffix}"], crashed.recover_log
    assert "bag_1" in crashed.recover_log and "salvaged" in crashed.recover_log

    with BagReader(out) as bag:
        got: dict[str, list[bytes]] = {t: [] for t in RATES}
        for conn, _, raw in bag.messages():
            got[conn.topic].append(raw)
    kept = {}
    for topic, raws in got.items():
        seqs = _seqs(raws)
        sent = crashed.sent[topic]
        assert seqs == list(range(len(seqs))), topic  # a gap-free prefix, in order
        due = sum(1 for t in sent if t <= crashed.killed_at - MAX_LOSS_S)
        lost_span = crashed.killed_at - (sent[len(seqs)] if len(seqs) < len(sent) else
                                         crashed.killed_at)
        print(f"{crashed.storage} {topic}: kept {len(seqs)} of {len(sent)} sent, "
              f"{sum(1 for t in sent if t <= crashed.killed_at)} before the kill; the first "
              f"lost one was sent {lost_span:.3f} s before the kill")
        assert len(seqs) >= due, (topic, len(seqs), due)
        kept[topic] = len(seqs)
    # the open split's messages are there (not only split 0's): counted by the metadata
    per_file = {f["path"]: f["message_count"] for f in info["files"]}
    assert per_file[f"bag_1{suffix}"] > 0 and info["message_count"] == sum(kept.values())

    # `cdpr-bag info` reads it; rosbags reads it; and a reader independent of rosbags
    shown = subprocess.run([str(BIN / "cdpr-bag"), "info", "--json", str(out)],
                           env=crashed.env, capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0, shown.stderr
    summary = json.loads(shown.stdout)
    assert summary["message_count"] == info["message_count"]
    assert not summary["incomplete"] and not summary["unlisted"], summary
    with Reader(out) as reader:
        assert reader.message_count == info["message_count"]
    independent = {t: 0 for t in RATES}
    for name in files:
        if crashed.storage == "mcap":
            with (out / name).open("rb") as fh:
                reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                summary = reader.get_summary()
                assert summary is not None and summary.chunk_indexes, name
                assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
                for _, channel, _, msg in reader.iter_decoded_messages():
                    independent[channel.topic] += 1
                    assert msg.data.split()[0].isdigit()
        else:
            with sqlite3.connect(f"file:{out / name}?mode=ro", uri=True) as db:
                assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
                for topic, n in db.execute("SELECT t.name, count(*) FROM messages m JOIN "
                                           "topics t ON t.id = m.topic_id GROUP BY t.name"):
                    independent[topic] += n
            db.close()
    assert independent == kept


def test_recovered_bag_plays(crashed, ros_env):
    """bag_player plays the recovered bag: every message arrives (on the test's own domain)."""
    with BagReader(crashed.out) as bag:
        expected = {t: 0 for t in RATES}
        for conn, _, _ in bag.messages():
            expected[conn.topic] += 1
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("crash_play_sink", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    got = {t: 0 for t in RATES}
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    for topic in RATES:
        node.create_subscription(String, topic,
                                 lambda _msg, t=topic: got.__setitem__(t, got[t] + 1), qos)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    proc = subprocess.Popen(
        [str(BIN / "bag_player"), "--ros-args", "-p", f"bag:={crashed.out}", "-p", "rate:=4.0",
         "-p", "wait_for_subscribers:=1", "-p", "exit_when_done:=false"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while got != expected and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        log = proc.communicate(timeout=20)[0]
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        thread.join(timeout=2.0)
    assert got == expected, log
    assert proc.returncode == 0 and "Traceback" not in log, log


# ---- power cut --------------------------------------------------------------------------------

def _mcap_chunk_ends(data: bytes) -> list[int]:
    """End offsets of the complete chunk records (MCAP framing: magic, then opcode u8 and
    length u64 before each record)."""
    pos, ends = 8, []
    while pos + 9 <= len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        pos += 9 + length
        if pos > len(data):
            break
        if opcode == 0x06:
            ends.append(pos)
    return ends


def _mcap_records(data: bytes, emit_chunks: bool = False) -> list:
    """The records the mcap stream reader gets from ``data`` before it ends."""
    records = []
    try:
        for record in StreamReader(io.BytesIO(data), emit_chunks=emit_chunks).records:
            records.append(record)
    except EndOfFile:
        pass
    return records


def _mcap_stream(data: bytes) -> list[tuple[str, int]]:
    """(topic, seq) of every message in ``data`` (the mcap stream reader, up to its end)."""
    channels: dict[int, str] = {}
    got = []
    for record in _mcap_records(data):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            got.append((channels[record.channel_id], _seqs([record.data])[0]))
    return got


def _cuts(size: int) -> list[int]:
    return sorted({random.Random(seed).randrange(size + 1) for seed in CUT_SEEDS} | {size})


def test_power_cut_keeps_everything_completed_before_the_cut(crashed, tmp_path):
    """The split the kill left, cut at random bytes (fixed seeds): `cdpr-bag recover FILE`
    writes a valid file with everything completed on disk before the cut. MCAP: every complete
    chunk (chunks close every flush_period: none spans 1 s). sqlite3: SQLite writes the split
    only into its WAL between checkpoints, so a power cut cuts the WAL; every transaction
    committed before the cut is kept (commits come every flush_period)."""
    if crashed.storage == "mcap":
        _mcap_power_cut(crashed, tmp_path)
    else:
        _sqlite3_power_cut(crashed, tmp_path)


def _recover_file(crashed: Crash, path: Path) -> Path:
    done = subprocess.run([str(BIN / "cdpr-bag"), "recover", str(path)], env=crashed.env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    out = path.with_name(f"{path.stem}_recovered{path.suffix}")
    assert out.is_file(), done.stdout
    return out


def _mcap_power_cut(crashed: Crash, tmp_path: Path) -> None:
    data = next(crashed.left.glob("*.mcap")).read_bytes()
    chunks = [r for r in _mcap_records(data, emit_chunks=True) if isinstance(r, Chunk)]
    assert len(chunks) >= 2, "the open split has no chunk on disk"  # ~1.5 s of it at the kill
    for chunk in chunks:  # closed on time, whatever the message rate
        assert chunk.message_end_time - chunk.message_start_time < MAX_LOSS_S * 1e9
    for cut in _cuts(len(data)):
        complete = max((e for e in _mcap_chunk_ends(data) if e <= cut), default=8)
        expected = _mcap_stream(data[:complete])
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(data[:cut])
        with _recover_file(crashed, path).open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_summary() is not None
            got = [(channel.topic, int(msg.data.split()[0]))
                   for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False)]
        assert got == expected, (cut, len(data), len(got), len(expected))
    assert len(_mcap_stream(data)) == sum(
        1 for _ in BagReader(crashed.out / "bag_1.mcap").messages())


def _wal_commit_ends(wal: bytes) -> list[int]:
    """End offsets of the WAL's commit frames (SQLite WAL format: a 32-byte header with the
    page size at byte 8; frames of a 24-byte header, whose bytes 4-8 are non-zero in a commit
    frame, and one page)."""
    page = struct.unpack_from(">I", wal, 8)[0]
    ends, pos = [], 32
    while pos + 24 + page <= len(wal):
        if struct.unpack_from(">I", wal, pos + 4)[0]:
            ends.append(pos + 24 + page)
        pos += 24 + page
    return ends


def _sqlite_rows(db: Path) -> list[tuple[str, int]]:
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT t.name, m.data FROM messages m JOIN topics t "
                            "ON t.id = m.topic_id ORDER BY m.id").fetchall()
    conn.close()
    return [(topic, _seqs([raw])[0]) for topic, raw in rows]


def _split_copy(crashed: Crash, dest: Path, wal_size: int) -> Path:
    """The split the kill left, with its WAL cut to ``wal_size`` bytes."""
    dest.mkdir()
    for file in crashed.left.iterdir():
        shutil.copy(file, dest / file.name)
    wal = next(dest.glob("*.db3-wal"))
    with wal.open("r+b") as fh:
        fh.truncate(wal_size)
    return next(dest.glob("*.db3"))


def _sqlite3_power_cut(crashed: Crash, tmp_path: Path) -> None:
    wal = next(crashed.left.glob("*.db3-wal")).read_bytes()
    commits = _wal_commit_ends(wal)
    assert len(commits) >= 2, "the open split has too few commits on disk"  # ~1.5 s of it
    counts = [len(_sqlite_rows(_split_copy(crashed, tmp_path / f"at_{end}", end)))
              for end in commits]
    assert counts == sorted(counts) and counts[-1] > counts[0]  # commits add messages
    for cut in _cuts(len(wal)):
        complete = max((e for e in commits if e <= cut), default=0)
        expected = _sqlite_rows(_split_copy(crashed, tmp_path / f"ref_{cut}", complete))
        got = _sqlite_rows(_recover_file(crashed, _split_copy(crashed, tmp_path / f"cut_{cut}",
                                                              cut)))
        assert got == expected, (cut, len(wal), len(got), len(expected))
    with BagReader(crashed.out / "bag_1.db3") as bag:
        assert counts[-1] == sum(1 for _ in bag.messages())


# ---- a folder a killed recorder left --------------------------------------------------------

def test_unfinished_split_is_locked_while_written_and_refused_as_a_new_output(tmp_path):
    """recover waits for a live writer (its .active/ lock); a new recording refuses a folder
    with a killed recorder's split and names the fix."""
    _, msgdef, digest = MessageDefinitions().installed("std_msgs/msg/String")
    writer = BagWriter(tmp_path / "live")
    writer.add_topic(TopicSpec("/s", "std_msgs/msg/String", msgdef, digest))
    writer.write("/s", 1, b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00")
    with pytest.raises(BagError, match="being written"):
        recover_bag(tmp_path / "live")
    writer.close()
    assert not (tmp_path / "live" / ".active").exists()
    (tmp_path / "killed" / ".active" / "killed_0").mkdir(parents=True)
    with pytest.raises(BagError, match="cdpr-bag recover"):
        BagWriter(tmp_path / "killed")
