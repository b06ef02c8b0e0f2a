"""Bags read right or not at all (issue #22 part 5): compression found in the data wherever a
bag is read, the player's last line saying what its readers acknowledged, and reindex refusing
the metadata versions that info and the player refuse.

The compressed bags are written here by rosbags' Writer (per-message and per-file zstd, as
`ros2 bag record --compression-mode message|file` writes them); the players are real processes
over real DDS (isolated domain: conftest.py), one of their subscribers a process stopped with
SIGSTOP so that it cannot acknowledge.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml
from _bag_helpers import spun_node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from std_msgs.msg import String
from test_bag_nodes import DEEP, Sink, call, call_trigger, start, stop, wait_until

from cdpr_ros.bags import BagError, BagReader, BagWriter, MessageDefinitions, TopicSpec, summarize
from cdpr_ros.bags.qos import qos_from_profile
from cdpr_ros.cli import bag as bag_cli

TOPIC = "/zbag/s"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
N = 9
STORAGE = {"sqlite3": (StoragePlugin.SQLITE3, ".db3"), "mcap": (StoragePlugin.MCAP, ".mcap")}


@pytest.fixture(scope="module")
def ros():
    """A node of this process, spun in a background thread."""
    with spun_node("bag_reading_peer") as node:
        yield node


def plain_messages() -> list[bytes]:
    defs = MessageDefinitions()
    defs.get("std_msgs/msg/String")  # registers the type
    store = defs.typestore
    return [bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](f"m{i}"),
                                      "std_msgs/msg/String")) for i in range(N)]


def compressed_bag(path: Path, storage: str, mode: CompressionMode) -> Path:
    """A bag folder of N std_msgs/String messages, zstd-compressed per message or per file."""
    text, rihs01 = MessageDefinitions().get("std_msgs/msg/String")
    writer = Writer(path, version=9, storage_plugin=STORAGE[storage][0])
    writer.set_compression(mode, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection(TOPIC, "std_msgs/msg/String", msgdef=text, rihs01=rihs01)
        for i, raw in enumerate(plain_messages()):
            writer.write(conn, 1_000_000_000 + i * 10_000_000, raw)
    return path


def set_metadata(bag: Path, **values: object) -> None:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"].update(values)
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))


def read_all(path: Path) -> list[bytes]:
    with BagReader(path) as bag:
        return [raw for _, _, raw in bag.messages()]


# ---- 1. compression found in the data -------------------------------------------------------

@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_per_message_zstd_is_decompressed_wherever_the_bag_is_read(tmp_path, capsys, storage):
    """A per-message zstd bag read as a bare file, from a folder without metadata.yaml and with
    a metadata.yaml that says none: the messages come out as CDR (before, the bare file and the
    folders gave the zstd frames as messages and info said 'Compression: none')."""
    suffix = STORAGE[storage][1]
    good = compressed_bag(tmp_path / "good", storage, CompressionMode.MESSAGE)
    data = good / f"good{suffix}"
    with Reader(data) as raw:  # rosbags alone gives the file's zstd frames
        assert all(d[:4] == ZSTD_MAGIC for _, _, d in raw.messages())
    no_meta = tmp_path / "no_meta"
    no_meta.mkdir()
    shutil.copy(data, no_meta)
    says_none = tmp_path / "says_none"
    shutil.copytree(good, says_none)
    set_metadata(says_none, compression_format="", compression_mode="")
    expected = plain_messages()
    for path, found in ((good, "zstd (message)"), (data, "zstd (message, found in the data)"),
                        (no_meta, "zstd (message, found in the data)"),
                        (says_none, "zstd (message, found in the data; metadata.yaml says "
                                    "none)")):
        assert read_all(path) == expected, path
        assert summarize(path).compression == found, path
        assert bag_cli.main(["info", str(path)]) == 0
        assert f"Compression:  {found}" in capsys.readouterr().out


def test_metadata_that_says_message_over_plain_data_is_refused_and_reindex_fixes_it(tmp_path,
                                                                                    capsys):
    """metadata.yaml says per-message zstd, the messages are plain CDR: refused at open in one
    line (it failed at the first message, mid-playback); reindex then records no compression
    (it kept the stale 'message')."""
    bag = tmp_path / "plain"
    writer = BagWriter(bag, storage="sqlite3")
    text, rihs01 = MessageDefinitions().get("std_msgs/msg/String")
    writer.add_topic(TopicSpec(TOPIC, "std_msgs/msg/String", text, rihs01))
    for i, raw in enumerate(plain_messages()):
        writer.write(TOPIC, 1_000_000_000 + i, raw)
    writer.close()
    set_metadata(bag, compression_format="zstd", compression_mode="message")
    assert bag_cli.main(["info", str(bag)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "says compression_mode: message, but the messages of " \
        "plain_0.db3 are not zstd frames; run cdpr-bag reindex" in err, err
    with pytest.raises(BagError, match="are not zstd frames"):
        BagReader(bag)
    assert bag_cli.main(["reindex", str(bag)]) == 0
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["compression_format"], meta["compression_mode"]) == ("", "")
    assert read_all(bag) == plain_messages()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_whole_file_zstd_is_read_as_a_file_and_a_metadata_that_hides_it_refused(tmp_path,
                                                                                capsys, storage):
    """A .db3.zstd / .mcap.zstd split plays as a bare file or alone in a folder without
    metadata.yaml (it was 'not a bag' / refused); a metadata.yaml that lists it but says no
    compression is refused in one line naming the file (it failed in sqlite or mcap)."""
    suffix = STORAGE[storage][1]
    bag = compressed_bag(tmp_path / "whole", storage, CompressionMode.FILE)
    packed = bag / f"whole{suffix}.zstd"
    assert packed.read_bytes()[:4] == ZSTD_MAGIC
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(packed, alone)
    for path in (bag, packed, alone):
        assert read_all(path) == plain_messages(), path
        assert summarize(path).compression == "zstd (file)", path
    set_metadata(bag, compression_format="", compression_mode="none")
    assert bag_cli.main(["info", str(bag)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and (f"says compression_mode: none, but whole{suffix}.zstd is "
                                     "a zstd-compressed file") in err, err
    garbage = tmp_path / f"garbage{suffix}.zstd"
    garbage.write_bytes(ZSTD_MAGIC + bytes(64))
    assert bag_cli.main(["info", str(garbage)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot decompress {garbage}" in err, err


@pytest.mark.ros
@pytest.mark.slow
def test_player_plays_a_bare_per_message_zstd_db3_decompressed(ros, ros_env, tmp_path):
    """The case found: a bare per-message zstd .db3 played into a typed subscriber (it got 0 of
    9: the player published the zstd frames)."""
    bag = compressed_bag(tmp_path / "z", "sqlite3", CompressionMode.MESSAGE)
    got: list[str] = []
    sub = ros.create_subscription(String, TOPIC, lambda m: got.append(m.data), DEEP)
    proc = start("bag_player", ros_env, {"bag": bag / "z.db3", "wait_for_subscribers": 1})
    try:
        log, _ = proc.communicate(timeout=60)
        wait_until(lambda: len(got) >= N, 10.0, f"{N} messages")
    finally:
        ros.destroy_subscription(sub)
        if proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    assert got == [f"m{i}" for i in range(N)]


# ---- 2. what the readers acknowledged --------------------------------------------------------

STALLED_READER = """
import sys
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("stalled_reader")
node.create_subscription(String, sys.argv[1], lambda m: None,
                         QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
print("ready", flush=True)
rclpy.spin(node)
"""


def string_topics_bag(path: Path, topics: dict[str, tuple[int, QoSProfile | None]]) -> None:
    """A bag of std_msgs/String: per topic a count of messages 1 ms apart and the offered QoS
    recorded (None: none, which plays reliable)."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    store = defs.typestore
    writer = BagWriter(path)
    for topic, (_, qos) in topics.items():
        writer.add_topic(TopicSpec(topic, "std_msgs/msg/String", text, rihs01,
                                   (qos_from_profile(qos),) if qos else ()))
    rows = sorted((1_000_000_000 + k * 1_000_000 + j, topic, k)
                  for j, (topic, (count, _)) in enumerate(topics.items()) for k in range(count))
    for stamp, topic, k in rows:
        writer.write(topic, stamp, bytes(store.serialize_cdr(
            store.types["std_msgs/msg/String"](f"{topic} {k}"), "std_msgs/msg/String")))
    writer.close()


@pytest.mark.ros
@pytest.mark.slow
def test_player_says_what_each_reader_acknowledged(ros, ros_env, tmp_path):
    """Reliable into a deep subscriber: all acknowledged (and it has them all); best effort:
    cannot know; a subscriber stopped with SIGSTOP: not all acknowledged within ack_timeout, a
    warning. Before, the player only said 'N message(s) published'."""
    from cdpr_msgs.srv import Burst

    best = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    counts = {"/ack/stalled": 40, "/ack/kept": 300, "/ack/best": 200}
    string_topics_bag(tmp_path / "ack", {"/ack/stalled": (counts["/ack/stalled"], None),
                                         "/ack/kept": (counts["/ack/kept"], None),
                                         "/ack/best": (counts["/ack/best"], best)})
    reader = subprocess.Popen([sys.executable, "-c", STALLED_READER, "/ack/stalled"],
                              env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    kept = Sink(ros, {"/ack/kept": String}, DEEP)
    lossy = Sink(ros, {"/ack/best": String}, best)
    proc = None
    try:
        assert reader.stdout is not None and reader.stdout.readline().strip() == "ready"
        threading.Thread(target=reader.stdout.read, daemon=True).start()  # drain
        proc = start("bag_player", ros_env, {"bag": tmp_path / "ack", "start_paused": True,
                                             "wait_for_subscribers": 1, "ack_timeout": 5.0,
                                             "rate": 5.0})
        # burst publishes once every topic is matched (wait_for_subscribers): then stop the
        # stalled reader, which can no longer acknowledge anything
        assert call(ros, Burst, "/bag_player/burst", Burst.Request(num_messages=1)) \
            .actually_burst == 1
        reader.send_signal(signal.SIGSTOP)
        assert call_trigger(ros, "/bag_player/resume").success
        log, _ = proc.communicate(timeout=60)
        # acknowledged means queued at the deep subscriber: it takes every one of them
        wait_until(lambda: kept.count() >= counts["/ack/kept"], 10.0, "the kept messages")
    finally:
        kept.close()
        lossy.close()
        reader.kill()  # SIGKILL ends a stopped process too
        reader.wait(timeout=10)
        if proc is not None and proc.poll() is None:
            stop(proc, signal.SIGKILL)
    assert proc.returncode == 0 and "Traceback" not in log, log
    line = next(x for x in log.splitlines() if "playback done" in x)
    print(line)
    assert "[WARN]" in line, line
    total = sum(counts.values())
    assert f"playback done: {total} message(s) published; " in line, line
    assert (f"/ack/kept: {counts['/ack/kept']} published, all acknowledged by its 1 "
            "subscriber(s) [reliable, volatile, keep_last 1000]") in line, line
    assert (f"/ack/best: {counts['/ack/best']} published, delivery unknown (best effort: "
            "nothing is acknowledged) [best_effort, volatile, keep_last 1000]") in line, line
    assert (f"/ack/stalled: {counts['/ack/stalled']} published, NOT all acknowledged by its 1 "
            "subscriber(s) within ack_timeout 5 s [reliable, volatile, keep_last 1000]") \
        in line, line


@pytest.mark.ros
def test_player_says_it_cannot_know_without_a_subscriber(ros_env, tmp_path):
    string_topics_bag(tmp_path / "alone", {"/ack/nobody": (5, None)})
    proc = start("bag_player", ros_env, {"bag": tmp_path / "alone", "ack_timeout": 0.5})
    log, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, log
    line = next(x for x in log.splitlines() if "playback done" in x)
    assert "[INFO]" in line and ("/ack/nobody: 5 published, delivery unknown (no subscriber when "
                                 "playback ended) [reliable, volatile, keep_last 1000]") in line


# ---- 3. reindex refuses what info and the player refuse -------------------------------------

@pytest.mark.parametrize(("version", "says"), [
    ("99", "metadata version 99 is not supported: this reader takes versions 4 to 9"),
    ("3", "metadata version 3 is not supported"),
    ("banana", "version must be an integer (rosbag2 writes 4 to 9), got 'banana'")])
def test_reindex_refuses_a_metadata_version_that_info_refuses(tmp_path, capsys, version, says):
    bag = compressed_bag(tmp_path / "v", "sqlite3", CompressionMode.MESSAGE)
    meta = bag / "metadata.yaml"
    meta.write_text(re.sub(r"version: 9", f"version: {version}", meta.read_text(), count=1))
    before = (meta.read_bytes(), meta.stat().st_mtime_ns)
    for command in ("info", "reindex"):
        assert bag_cli.main([command, str(bag)]) == 1, command
        err = capsys.readouterr().err
        assert err.startswith("cdpr-bag: error: ") and err.count("\n") == 1, err
        assert says in err and str(meta) in err, err
    assert (meta.read_bytes(), meta.stat().st_mtime_ns) == before  # nothing rewritten
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "v.db3"]
