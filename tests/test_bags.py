"""cdpr_ros.bags and cdpr-bag, without DDS: definitions, rolling-split writer, fixture bags, CLI,
playback planning, and the bag nodes' parameter tables and config files.

The fixture bags (real `ros2 bag` output, read-only) live in ../shared/fixtures/rosbag2 beside
the repo; tests that need them skip when it is absent. Nothing may be written into that folder.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sqlite3
import subprocess
import time
from collections import deque
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cdpr_ros.bags import (
    COMPRESSIONS,
    STORAGES,
    BagError,
    BagReader,
    BagWriter,
    MessageDefinitions,
    PlaybackClock,
    Prefetch,
    SnapshotBuffer,
    TopicSelection,
    TopicSpec,
    find_interface_file,
    format_summary,
    merge_by_time,
    parse_remap,
    plan_playback,
    playback_window,
    summarize,
)
from cdpr_ros.bags.metadata import EMPTY_START, time_span
from cdpr_ros.cli import bag as bag_cli
from cdpr_ros.nodes import bag_player, bag_recorder

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = REPO / ".venv" / "bin"
FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "rosbag2"
needs_fixtures = pytest.mark.skipif(
    not FIXTURES.is_dir(), reason=f"fixture bags not present at {FIXTURES} (a plain clone has "
    "none; they live in the workspace's shared/ folder)")
FIXTURE_BAGS = sorted(p.name for p in FIXTURES.iterdir() if p.is_dir()) if FIXTURES.is_dir() \
    else []
CDPR_TYPES = ["cdpr_msgs/msg/EndEffectorState", "cdpr_msgs/msg/CableForces",
              "cdpr_msgs/msg/TrajectorySetpoint"]
STATE = "cdpr_msgs/msg/EndEffectorState"


def listing(root: Path) -> list[tuple[str, int, int, int]]:
    """Every path under root with size, mtime and mode: must not change while we read."""
    return sorted((str(p.relative_to(root)), p.stat().st_size, p.stat().st_mtime_ns,
                   p.stat().st_mode) for p in root.rglob("*"))


@pytest.fixture(scope="module", autouse=True)
def _fixtures_untouched():
    before = listing(FIXTURES) if FIXTURES.is_dir() else None
    yield
    if before is not None:
        assert listing(FIXTURES) == before, "the read-only fixture folder was modified"


def typestore_for(bag: BagReader):
    """Jazzy's types plus every definition stored in the bag (what a reader without our
    packages has)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for conn in bag.connections:
        if conn.msgdef.format == MessageDefinitionFormat.MSG \
                and conn.msgtype not in store.fielddefs:
            try:
                store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            except Exception:  # test_msgs/srv/BasicTypes_Event: rosbags cannot parse it
                pass
    return store


def state_message(store, i: int, empty: bool = False):
    """An EndEffectorState built from rosbags' types (no rclpy here)."""
    t = store.types
    arr = np.array([], dtype=np.float64) if empty else np.array([i, i + 0.5])
    return t[STATE](
        t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](i, 7), "world"),
        t["geometry_msgs/msg/Point"](1.0 * i, 2.0, 3.0),
        t["geometry_msgs/msg/Vector3"](0.1, 0.2, 0.3), arr, arr * 2)


# ---- message definitions ---------------------------------------------------------------------

@pytest.mark.parametrize("msgtype", [*CDPR_TYPES, "std_msgs/msg/String", "geometry_msgs/msg/Twist",
                                     "visualization_msgs/msg/MarkerArray"])
def test_definitions_come_from_installed_msg_files(msgtype):
    defs = MessageDefinitions()
    text, rihs01 = defs.get(msgtype)
    # rosidl's hash (the .json beside the .msg) equals the one rosbags computes from the text
    assert rihs01.startswith("RIHS01_") and rihs01 == defs.typestore.hash_rihs01(msgtype)
    assert find_interface_file(msgtype, ".json") is not None
    # the text alone is enough for a fresh reader: it parses into the same fields
    fresh = get_typestore(Stores.EMPTY)
    fresh.register(get_types_from_msg(text, msgtype))
    assert fresh.hash_rihs01(msgtype) == rihs01
    if msgtype.startswith("cdpr_msgs/"):
        assert "MSG: std_msgs/Header" in text and "MSG: builtin_interfaces/Time" in text


def test_missing_definition_is_a_clear_error():
    with pytest.raises(BagError, match="no installed .msg definition for nope_msgs/msg/X"):
        MessageDefinitions().get("nope_msgs/msg/X")


# ---- writer ----------------------------------------------------------------------------------

def write_state_bag(path: Path, storage: str, compression: str, n: int, split_ns: int):
    defs = MessageDefinitions()
    store = defs.typestore
    text, rihs01 = defs.get(STATE)
    writer = BagWriter(path, storage=storage, compression=compression, max_duration_ns=split_ns)
    writer.add_topic(TopicSpec("/state", STATE, text, rihs01))
    sent = []
    for i in range(n):
        raw = bytes(store.serialize_cdr(state_message(store, i, empty=i % 3 == 0), STATE))
        writer.write("/state", 1_000 + 10 * i, raw)
        sent.append(raw)
    return writer, sent


@pytest.mark.parametrize("storage,compression", [("mcap", "none"), ("mcap", "zstd"),
                                                 ("sqlite3", "none"), ("sqlite3", "zstd")])
def test_writer_rolls_splits_into_one_bag(tmp_path, storage, compression):
    bag = tmp_path / "run"
    writer, sent = write_state_bag(bag, storage, compression, n=25, split_ns=100)
    writer.close()
    suffix = ".mcap" if storage == "mcap" else ".db3"
    files = [f"run_{k}{suffix}" for k in range(3)]
    assert sorted(p.name for p in bag.iterdir()) == sorted([*files, "metadata.yaml"])
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == storage
    assert info["relative_file_paths"] == files and info["message_count"] == 25
    assert [f["message_count"] for f in info["files"]] == [10, 10, 5]
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000
    assert info["duration"]["nanoseconds"] == 240
    (topic,) = info["topics_with_message_count"]
    assert topic["message_count"] == 25 and topic["topic_metadata"]["type"] == STATE
    if storage == "sqlite3" and compression == "zstd":
        assert (info["compression_mode"], info["compression_format"]) == ("message", "zstd")
    with Reader(bag) as reader:  # plain rosbags
        assert [raw for _, _, raw in reader.messages()] == sent
    if storage == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with (bag / files[1]).open("rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            (schema,) = reader.get_summary().schemas.values()
            assert (schema.name, schema.encoding) == (STATE, "ros2msg")
            decoded = [m.decoded_message for m in reader.iter_decoded_messages()]
            assert [d.header.stamp.sec for d in decoded] == list(range(10, 20))
            assert list(decoded[2].tensions) == [] and list(decoded[0].tensions) == [20.0, 21.0]
    else:
        uri = f"file:{bag / files[0]}?immutable=1"
        with sqlite3.connect(uri, uri=True) as conn:
            assert conn.execute("SELECT count(*) FROM messages").fetchone() == (10,)
            assert conn.execute("SELECT topic_type, encoding FROM message_definitions").fetchall() \
                == [(STATE, "ros2msg")]
        conn.close()


def test_writer_splits_by_size(tmp_path):
    writer, sent = write_state_bag(tmp_path / "s", "mcap", "none", n=10, split_ns=0)
    writer.max_size = 3 * len(sent[1])  # takes effect from the next message on
    for raw in sent:
        writer.write("/state", 5_000, raw)
    writer.close()
    with Reader(tmp_path / "s") as reader:
        assert len(reader.storage.files) > 3 and reader.message_count == 20


def test_writer_refuses_to_overwrite(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match="exists already; refusing to overwrite"):
        BagWriter(tmp_path / "bag")
    with pytest.raises(BagError, match="storage must be one of"):
        BagWriter(tmp_path / "other", storage="rosbag1")


def test_abandoned_writer_leaves_closed_splits_readable(tmp_path):
    """What a kill -9 leaves: closed splits listed and complete, the open one under .active/."""
    bag = tmp_path / "run"
    writer, sent = write_state_bag(bag, "mcap", "none", n=25, split_ns=100)
    del writer  # never closed
    assert (bag / ".active" / "run_2").is_dir()
    with BagReader(bag) as reader:
        assert [raw for _, _, raw in reader.messages()] == sent[:20]
    summary = summarize(bag)
    assert summary.message_count == 20 and summary.incomplete == [".active/run_2/run_2.mcap"]


def test_reindex_relists_complete_splits(tmp_path, capsys):
    """A kill between closing a split and rewriting metadata.yaml: reindex recovers it."""
    bag = tmp_path / "run"
    writer, sent = write_state_bag(bag, "sqlite3", "zstd", n=25, split_ns=100)
    writer.close()
    good = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta = good["rosbag2_bagfile_information"]
    stale = {**meta, "relative_file_paths": meta["relative_file_paths"][:1],
             "files": meta["files"][:1]}
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": stale}))
    assert summarize(bag).unlisted == ["run_1.db3", "run_2.db3"]
    assert bag_cli.main(["reindex", str(bag)]) == 0
    assert "3 file(s), 25 messages" in capsys.readouterr().out
    new = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for key in ("relative_file_paths", "files", "message_count", "starting_time", "duration",
                "compression_mode", "compression_format", "topics_with_message_count"):
        assert new[key] == meta[key], key
    with Reader(bag) as reader:
        assert [raw for _, _, raw in reader.messages()] == sent


def test_reindex_of_a_lost_metadata_records_per_message_zstd(tmp_path, capsys):
    """Without metadata.yaml nothing says the messages are compressed: reindex sees the zstd
    frames and records it, so that a reader decompresses them (it wrote '' before)."""
    bag = tmp_path / "run"
    writer, sent = write_state_bag(bag, "sqlite3", "zstd", n=12, split_ns=100)
    writer.close()
    (bag / "metadata.yaml").unlink()
    assert bag_cli.main(["reindex", str(bag)]) == 0
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["compression_format"], meta["compression_mode"]) == ("zstd", "message")
    with Reader(bag) as reader:
        assert [raw for _, _, raw in reader.messages()] == sent
    plain = tmp_path / "plain"  # and an uncompressed bag stays uncompressed
    writer, _ = write_state_bag(plain, "sqlite3", "none", n=5, split_ns=0)
    writer.close()
    (plain / "metadata.yaml").unlink()
    assert bag_cli.main(["reindex", str(plain)]) == 0
    meta = yaml.safe_load((plain / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["compression_format"], meta["compression_mode"]) == ("", "")


def test_zstd_files_without_metadata_say_what_to_do_and_it_works(tmp_path, capsys):
    import zstandard

    bag = tmp_path / "run"
    writer, sent = write_state_bag(bag, "sqlite3", "none", n=12, split_ns=100)
    writer.close()
    (bag / "metadata.yaml").unlink()
    for db in bag.glob("*.db3"):  # as ros2 bag record --compression-mode file leaves them
        (bag / f"{db.name}.zstd").write_bytes(zstandard.ZstdCompressor().compress(db.read_bytes()))
        db.unlink()
    for command in ("info", "reindex"):
        assert bag_cli.main([command, str(bag)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "2 zstd-compressed split(s) (run_0.db3.zstd" in err, err
        assert f"zstd -d --rm {bag}/*.zstd), then run cdpr-bag reindex {bag}" in err
    for packed in bag.glob("*.zstd"):  # what it says to do
        packed.with_suffix("").write_bytes(
            zstandard.ZstdDecompressor().stream_reader(packed.read_bytes()).read())
        packed.unlink()
    assert bag_cli.main(["reindex", str(bag)]) == 0
    with Reader(bag) as reader:
        assert [raw for _, _, raw in reader.messages()] == sent


def test_empty_recording_is_a_valid_empty_bag(tmp_path):
    writer, _ = write_state_bag(tmp_path / "e", "sqlite3", "none", n=0, split_ns=100)
    writer.close()
    with BagReader(tmp_path / "e") as reader:
        assert reader.bounds() is None and list(reader.messages()) == []


# ---- fixture bags (written by ros2 bag) -------------------------------------------------------

EXPECTED_FIRST = {
    "sqlite3_humble_sensor_temperature_magfield": {
        "/my_magnetic_field": (1734119100085674077, lambda m: (
            m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z, m.header.frame_id)
            == (-9.081544233447742, -7.530175888454562, -3.0611717458257814, "")),
        "/my_temperature": (1734119100178277395, lambda m: (
            m.temperature, m.variance, m.header.stamp.sec) == (29.068787468933582, 0.0, 0)),
    },
    "mcap_humble_std_geometry_oneshot": {
        "/one_shot/twist": (1754127213064440150, lambda m: (m.linear.x, m.angular.z)
                            == (1.2, -0.6)),
        "/one_shot/vector3": (None, lambda m: (m.x, m.y, m.z) == (1.1, 2.2, 3.3)),
        "/one_shot/string": (None, lambda m: m.data == "Hello, World!"),
    },
    "mcap_humble_sensor_imu_jointstate_oneshot": {
        "/one_shot/imu": (None, lambda m: m.header.frame_id == "imu_link"
                          and (m.orientation.w, m.angular_velocity.z, m.linear_acceleration.y)
                          == (1.0, 0.3, 2.0)),
        "/one_shot/joint_state": (None, lambda m: list(m.name) == ["joint1", "joint2", "joint3"]
                                  and list(m.position) == [1.5, -0.5, 0.8]
                                  and list(m.effort) == [10.1, 10.2, 10.3]),
    },
    "sqlite3_split_5files_std_string": {
        "EEE": (1000, lambda m: m.data == "Hello, world! 0 - 0")},
    "mcap_split_5files_std_string": {
        "EEE": (1000, lambda m: m.data == "Hello, world! 0 - 0")},
    "sqlite3_test_msgs_cdr_v7": {
        # SOURCES.md says "all fields zero/False"; in fact int32_value is 123 in all three
        "/test_topic": (None, lambda m: not m.bool_value and m.int32_value == 123
                        and m.float64_value == 0.0 and m.uint64_value == 0),
        "/array_topic": (None, lambda m: list(m.bool_values) == [True, False, True])},
    "mcap_test_msgs_cdr_v7": {
        "/array_topic": (None, lambda m: list(m.bool_values) == [True, False, True])},
}


@needs_fixtures
@pytest.mark.parametrize("name", FIXTURE_BAGS)
def test_fixture_bags_read(name):
    path = FIXTURES / name
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    with BagReader(path) as bag:
        counts: dict[str, int] = {}
        first: dict[str, tuple[int, bytes]] = {}
        last = None
        for conn, stamp, raw in bag.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            first.setdefault(conn.topic, (stamp, raw))
            last = stamp
        expected = {t["topic_metadata"]["name"]: t["message_count"]
                    for t in meta["topics_with_message_count"] if t["message_count"]}
        assert counts == expected
        bounds = bag.bounds()
        assert bounds is None if not counts else bounds[1] == last
        if "split" in name:
            assert bounds == (1000, 2998)  # the yaml claims start 2623, duration 412
        store = typestore_for(bag)
        types = {c.topic: c.msgtype for c in bag.connections}
        for topic, (stamp, check) in EXPECTED_FIRST.get(name, {}).items():
            got_stamp, raw = first[topic]
            assert stamp is None or got_stamp == stamp
            assert check(store.deserialize_cdr(raw, types[topic])), topic


@needs_fixtures
def test_wal_fixture_opens_without_side_files():
    path = FIXTURES / "sqlite3_empty_no_messages"
    before = sorted(os.listdir(path))
    with BagReader(path) as bag:
        assert [c.topic for c in bag.connections] == ["/parameter_events", "/rosout"]
        assert list(bag.messages()) == []
    assert sorted(os.listdir(path)) == before  # no -wal / -shm


def test_pending_wal_frames_are_read_from_a_copy(tmp_path):
    """A crashed WAL-mode recording: the frames in -wal are read, the bag is left as it was."""
    writer, sent = write_state_bag(tmp_path / "src", "sqlite3", "none", n=3, split_ns=0)
    writer.close()
    db = tmp_path / "src" / "src_0.db3"
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA wal_autocheckpoint=0")
    conn.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (1, 5000, ?)",
                 (sent[0],))
    conn.commit()
    crashed = tmp_path / "crashed"
    shutil.copytree(tmp_path / "src", crashed)  # db3 + db3-wal, as a crash leaves them
    conn.close()
    assert (crashed / "src_0.db3-wal").stat().st_size > 0
    before = listing(crashed)
    with BagReader(crashed / "src_0.db3") as bag:
        assert [raw for _, _, raw in bag.messages()] == [*sent, sent[0]]
    assert listing(crashed) == before


# ---- cdpr-bag info ---------------------------------------------------------------------------

@needs_fixtures
def test_info_summarizes_a_fixture(capsys):
    assert bag_cli.main(["info", str(FIXTURES / "sqlite3_humble_sensor_temperature_magfield")]) == 0
    out = capsys.readouterr().out
    assert "sqlite3" in out and "Messages:     34" in out and "Duration:     16.006 s" in out
    assert "/my_temperature" in out and "sensor_msgs/msg/Temperature" in out
    assert "No message definition stored for: /my_magnetic_field, /my_temperature" in out
    assert bag_cli.main(["info", "--json", str(FIXTURES / "mcap_test_msgs_cdr_v7")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["version"] == 7 and {t["definition"] for t in data["topics"]} == {"ros2msg"}


def _corrupt_inputs(tmp: Path) -> dict[str, Path]:
    (tmp / "garbage.mcap").write_bytes(os.urandom(2000))
    (tmp / "garbage.db3").write_bytes(os.urandom(2000))
    (tmp / "yaml").mkdir()
    (tmp / "yaml" / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    (tmp / "nofiles").mkdir()
    (tmp / "nofiles" / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: {version: 9, relative_file_paths: [x_0.mcap]}\n")
    writer, _ = write_state_bag(tmp / "good", "mcap", "none", n=5, split_ns=0)
    writer.close()
    data = (tmp / "good" / "good_0.mcap").read_bytes()
    (tmp / "truncated.mcap").write_bytes(data[: len(data) // 2])
    return {"missing": tmp / "nope", "garbage.mcap": tmp / "garbage.mcap",
            "garbage.db3": tmp / "garbage.db3", "bad yaml": tmp / "yaml",
            "missing files": tmp / "nofiles", "truncated": tmp / "truncated.mcap",
            "not a bag": tmp / "yaml" / "metadata.yaml"}


def test_info_errors_are_one_line(tmp_path, capsys):
    for what, path in _corrupt_inputs(tmp_path).items():
        assert bag_cli.main(["info", str(path)]) == 1, what
        err = capsys.readouterr().err
        assert err.startswith("cdpr-bag: error: ") and err.count("\n") == 1, (what, err)
    exe = VENV_BIN / "cdpr-bag"
    if exe.exists():  # the installed entry point: exit status 1, no traceback
        proc = subprocess.run([str(exe), "info", str(tmp_path / "truncated.mcap")],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr
        assert "truncated.mcap" in proc.stderr


@pytest.mark.parametrize(("version", "says"), [
    ("3", "metadata version 3 is not supported: this reader takes versions 4 to 9"),
    ("10", "metadata version 10 is not supported"),
    ("banana", "version must be an integer (rosbag2 writes 4 to 9), got 'banana'"),
    ("5.0", "version must be an integer (rosbag2 writes 4 to 9), got 5.0")])
def test_a_metadata_version_outside_4_to_9_is_refused_in_one_line(tmp_path, capsys, version,
                                                                     says):
    writer, _ = write_state_bag(tmp_path / "bag", "mcap", "none", n=3, split_ns=0)
    writer.close()
    meta = tmp_path / "bag" / "metadata.yaml"
    meta.write_text(re.sub(r"version: 9", f"version: {version}", meta.read_text(), count=1))
    assert bag_cli.main(["info", str(tmp_path / "bag")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("cdpr-bag: error: ") and err.count("\n") == 1, err
    assert says in err and str(meta) in err
    with pytest.raises(BagError, match=re.escape(says)):
        BagReader(tmp_path / "bag")


@needs_fixtures
def test_info_shows_the_distro_a_humble_sqlite3_bag_records_in_its_schema_table(capsys):
    bag = FIXTURES / "sqlite3_humble_sensor_temperature_magfield"  # metadata version 5
    assert "ros_distro" not in (bag / "metadata.yaml").read_text()
    assert bag_cli.main(["info", str(bag)]) == 0
    assert "Version:      5  (ros_distro: humble)" in capsys.readouterr().out
    assert bag_cli.main(["info", "--json", str(bag)]) == 0
    assert json.loads(capsys.readouterr().out)["ros_distro"] == "humble"



@needs_fixtures
def test_info_of_a_sqlite3_bag_by_a_relative_path(capsys, monkeypatch):
    """`cdpr-bag info some/bag` from the folder above it: the sqlite3 schema lookup took the
    relative path as a file URI and raised ValueError (a traceback, not an answer)."""
    monkeypatch.chdir(FIXTURES)
    assert bag_cli.main(["info", "sqlite3_split_5files_std_string"]) == 0
    out = capsys.readouterr().out
    assert "Storage:      sqlite3, 5 file(s)" in out and "Messages:     6074" in out
    assert bag_cli.main(["info", "sqlite3_humble_sensor_temperature_magfield"]) == 0
    assert "(ros_distro: humble)" in capsys.readouterr().out


# ---- playback clock --------------------------------------------------------------------------

def test_playback_clock_rate_and_pause():
    now = [0]
    clock = PlaybackClock(1_000, rate=2.0, paused=False, now=lambda: now[0])
    assert clock.wall_due(3_000) == 1_000  # 2000 ns of bag time at 2x
    now[0] = 500
    assert clock.bag_now() == 2_000
    clock.set_paused(True)
    now[0] = 10_000
    assert clock.bag_now() == 2_000 and clock.wall_due(3_000) is None
    clock.set_paused(False)
    assert clock.wall_due(3_000) == 10_500
    clock.set_rate(1.0)
    assert clock.wall_due(3_000) == 11_000


def test_playback_window_is_relative_to_the_first_message():
    assert playback_window((5_000_000_000, 9_000_000_000), 0.05, 0.08) == \
        (5_050_000_000, 5_130_000_000)
    assert playback_window((5_000_000_000, 9_000_000_000), 0.0, 0.0) == (5_000_000_000, None)
    assert playback_window(None, 1.0, 0.0) == (1_000_000_000, None)  # an empty bag


def test_time_span_over_files_with_messages():
    def entry(start: int, duration: int, count: int) -> dict:
        return {"starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration}, "message_count": count}

    assert time_span([entry(300, 50, 2), entry(100, 10, 1), entry(0, 999, 0)]) == (100, 250)
    assert time_span([entry(EMPTY_START, 0, 0)]) == (EMPTY_START, 0)


# ---- topic selection, remaps, playback plan --------------------------------------------------

def test_topic_selection():
    sel = TopicSelection.of(["a", "/_hidden/listed"], "/cdpr/.*", False)
    assert sel.wants("/a") and sel.wants("/_hidden/listed") and sel.wants("/cdpr/state")
    assert not sel.wants("/cdpr/_x") and not sel.wants("/cdprx") and not sel.wants("/b")
    every = TopicSelection.of([], "", True)
    assert every.wants("/anything") and not every.wants("/x/_action/status")
    assert TopicSelection.of([], "", False).empty and not every.empty
    assert sel.describe() == "regex '/cdpr/.*', /_hidden/listed /a"
    with pytest.raises(BagError, match=r"invalid regex '\('"):
        TopicSelection.of([], "(", False)
    no_markers = TopicSelection.of(["/cdpr/markers", "/a"], "/cdpr/.*", True, "/cdpr/mark.*")
    assert not no_markers.wants("/cdpr/markers") and not no_markers.wants("/cdpr/marker_x")
    assert no_markers.wants("/cdpr/state") and no_markers.wants("/a")
    assert no_markers.wants("/other")  # all:=true still takes the rest
    assert no_markers.describe().endswith("excluding '/cdpr/mark.*'")
    with pytest.raises(BagError, match=r"invalid regex '\['"):
        TopicSelection.of([], "", True, "[")


def test_repeated_topics_start_every_later_split_at_its_edge(tmp_path):
    defs = MessageDefinitions()
    store = defs.typestore
    text, rihs01 = defs.get(STATE)
    latched_def = defs.get("std_msgs/msg/String")
    writer = BagWriter(tmp_path / "b", storage="mcap", max_duration_ns=100)
    writer.add_topic(TopicSpec("/state", STATE, text, rihs01))
    writer.add_topic(TopicSpec("/mode", "std_msgs/msg/String", *latched_def), repeat=True)
    mode = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data="auto"),
                                     "std_msgs/msg/String"))
    writer.write("/mode", 1_000, mode)
    for i in range(30):  # three splits of 100 ns of states
        raw = bytes(store.serialize_cdr(state_message(store, i), STATE))
        writer.write("/state", 1_000 + 10 * i, raw)
    writer.close()
    files = sorted((tmp_path / "b").glob("*.mcap"))
    assert len(files) == 3
    edges, previous_end = [], None
    for path in files:  # each split has the mode, the later ones stamped at the split edge
        with Reader(path) as reader:
            stamps = [(c.topic, t) for c, t, _ in reader.messages()]
            assert [raw for c, _, raw in reader.messages() if c.topic == "/mode"] == [mode]
        assert stamps == sorted(stamps, key=lambda x: x[1])
        edges.append(next(t for topic, t in stamps if topic == "/mode"))
        if previous_end is not None:
            assert edges[-1] == previous_end
        previous_end = max(t for _, t in stamps)
    assert edges[0] == 1_000 and edges[1] < edges[2]
    with Reader(tmp_path / "b") as reader:
        assert reader.message_count == 31 + 2 == writer.message_count
    empty_tail = BagWriter(tmp_path / "c", storage="mcap")  # a split of repeats only is dropped
    empty_tail.add_topic(TopicSpec("/mode", "std_msgs/msg/String", *latched_def), repeat=True)
    empty_tail.write("/mode", 5, mode)
    empty_tail.split()
    empty_tail.close()
    assert [p.name for p in sorted((tmp_path / "c").glob("*.mcap"))] == ["c_0.mcap"]
    assert empty_tail.message_count == 1


def test_parse_remap():
    assert parse_remap(["a:=/b", " /c := d "]) == {"/a": "/b", "/c": "/d"}
    for bad in ("/a", ":=/b", "/a:="):
        with pytest.raises(ValueError, match=f"remap rule '{bad}' is not 'from:=to'"):
            parse_remap([bad])
    with pytest.raises(ValueError, match="remap rule '/a:=/b c': no spaces"):
        parse_remap(["/a:=/b c"], lambda name: "no spaces" if " " in name else "")


def connection(cid: int, topic: str, msgtype: str) -> Connection:
    return Connection(cid, topic, msgtype, MessageDefinition(MessageDefinitionFormat.NONE, ""),
                      "", 1, ConnectionExtRosbag2("cdr", []), None)


def test_playback_plan_filters_renames_and_skips():
    conns = [connection(1, "/a", "std_msgs/msg/String"), connection(2, "b", "std_msgs/msg/String"),
             connection(3, "/c", "nope_msgs/msg/X"), connection(4, "/d", "std_msgs/msg/Bool"),
             connection(5, "/a", "std_msgs/msg/String")]  # a second publisher of /a
    plan = plan_playback([conns], set(), {"/b": "/a", "/d": "/a", "/zz": "/y"},
                         lambda t: not t.startswith("nope"))
    assert list(plan.outputs) == ["/a"] and plan.outputs["/a"][1] is conns[0]
    assert plan.routes == {(0, 1): "/a", (0, 2): "/a", (0, 5): "/a"}
    assert plan.skipped == {"/c": "nope_msgs/msg/X",
                            "/d": "std_msgs/msg/Bool, /a already plays std_msgs/msg/String"}
    assert plan.unused_remaps == ["/zz"] and plan.missing == []
    only = plan_playback([conns], {"/b", "/nope"}, {}, lambda t: True)
    assert only.routes == {(0, 2): "/b"} and only.missing == ["/nope"]


def test_playback_plan_regex_exclude_and_several_bags():
    first = [connection(1, "/a", "std_msgs/msg/String"), connection(2, "/b/x", "std_msgs/msg/Bool")]
    second = [connection(1, "/b/y", "std_msgs/msg/Bool"), connection(2, "/c", "std_msgs/msg/Bool")]
    plan = plan_playback([first, second], {"/a"}, {}, lambda t: True, re.compile("/b/.*"),
                         re.compile(".*/y"))
    assert plan.routes == {(0, 1): "/a", (0, 2): "/b/x"}  # /b/y excluded, /c not chosen
    everything_but = plan_playback([first, second], set(), {}, lambda t: True,
                                   exclude=re.compile("/b/.*"))
    assert everything_but.routes == {(0, 1): "/a", (1, 2): "/c"}
    # the same id in two bags: two routes; a topic in both: one publisher (the first's QoS)
    both = plan_playback([first, [connection(1, "/a", "std_msgs/msg/String")]], set(), {},
                         lambda t: True)
    assert both.routes == {(0, 1): "/a", (0, 2): "/b/x", (1, 1): "/a"}
    assert both.outputs["/a"][1] is first[0]


def test_merge_by_time_interleaves_bags_and_tags_them():
    a = [(None, 10, b"a0"), (None, 30, b"a1"), (None, 30, b"a2")]
    b = [(None, 20, b"b0"), (None, 30, b"b1"), (None, 40, b"b2")]
    merged = [(i, m[1], m[2]) for i, m in merge_by_time([a, b])]
    assert merged == [(0, 10, b"a0"), (1, 20, b"b0"), (0, 30, b"a1"), (0, 30, b"a2"),
                      (1, 30, b"b1"), (1, 40, b"b2")]


def test_prefetch_pays_a_slow_read_while_waiting_not_when_the_item_is_due():
    """A split file opened (a slow item of the source) is read by fill() while the consumer
    waits; its next() then costs nothing. Read inline (before), it waited the whole stall."""
    def source():
        for i in range(20):
            if i == 10:
                time.sleep(0.2)  # opening the next split
            yield i

    ahead = Prefetch(source(), depth=100)
    ahead.fill(time.monotonic_ns() + 2_000_000_000)  # the wait before the first item is due
    waits = []
    for _ in range(20):
        t = time.perf_counter()
        next(ahead)
        waits.append(time.perf_counter() - t)
    with pytest.raises(StopIteration):
        next(ahead)
    assert max(waits) < 0.05, waits


def test_prefetch_stops_at_its_deadline_and_depth_and_raises_where_it_reads():
    clock = iter(range(0, 10**6, 10))  # 10 ns per call to now()
    ahead = Prefetch(iter(range(100)), depth=50, now=lambda: next(clock))
    ahead.fill(35)  # now() = 0, 10, 20, 30 are before it: four items read, then 40 is not
    assert ahead._buffer == deque([0, 1, 2, 3])
    ahead.fill(10**9)
    assert len(ahead._buffer) == 50  # the depth
    assert list(ahead) == list(range(100))  # the buffer first, then read inline

    def failing():
        yield 1
        raise BagError("cannot read messages from x: broken chunk")

    broken = Prefetch(failing())
    with pytest.raises(BagError, match="broken chunk"):
        broken.fill(time.monotonic_ns() + 10**9)


# ---- the bag nodes' parameter tables and config files ------------------------------------------

NODE_TABLES = {"bag_recorder": bag_recorder, "bag_player": bag_player}


def test_recorder_table_checks():
    table, validate = bag_recorder.PARAMETERS, bag_recorder.validate
    assert table["storage"].choices == STORAGES and table["compression"].choices == COMPRESSIONS
    values = table.defaults()
    for name, bad in (("storage", "rosbag1"), ("compression", "lz4")):  # from the choices
        reason = table.check({name: bad}, {**values, name: bad}, validate)
        assert reason and name in reason and repr(bad) in reason
        assert ", ".join(table[name].choices) in reason
    assert table.check(values, values, validate) == \
        "nothing to record: set topics, regex, all:=true, services or all_services:=true"
    ok = {**values, "topics": ["/a"]}
    assert table.check(ok, ok, validate) is None
    services = {**values, "services": ["/trajectory_publisher/start"]}
    assert table.check(services, services, validate) is None
    assert validate({"services": ["/a b"]}, values).startswith("services: invalid topic name")
    assert validate({"regex": "("}, ok).startswith("regex: invalid regex '('")
    assert validate({"topics": ["/a b"]}, ok).startswith("topics: invalid topic name '/a b'")
    assert validate({"paused": True}, {**values, "paused": True}) is None  # run-time set


def test_player_table_checks():
    table, validate = bag_player.PARAMETERS, bag_player.validate
    values = {**table.defaults(), "bag": "some/bag"}
    assert table.check(values, values, validate) is None
    assert validate({"bag": ""}, values).startswith("bag: give the bag folder")
    assert validate({"remap": ["/a"]}, values) == "remap: remap rule '/a' is not 'from:=to'"
    assert validate({"remap": ["/a:=/b c"]}, values).startswith("remap: remap rule '/a:=/b c': ")
    assert validate({"topics": ["/ok", "/1bad"]}, values).startswith(
        "topics: invalid topic name '/1bad'")
    assert validate({"bag": "", "bags": ["a", "b"]}, values) is None  # bags alone will do
    assert validate({"regex": "(["}, values).startswith("regex: invalid regex '(['")
    assert validate({"exclude": "*"}, values).startswith("exclude: invalid regex '*'")
    assert validate({"playback_until_sec": 5.0, "playback_until_nsec": 7}, values) == (
        "playback_until_sec and playback_until_nsec: give one of them, not both")


@pytest.mark.parametrize("node", sorted(NODE_TABLES))
def test_units_are_in_unit_not_in_the_description(node):
    for p in NODE_TABLES[node].PARAMETERS:
        assert not p.description.startswith(("s ", "s;", "Hz ", "bytes ")), p.name


def test_snapshot_buffer_keeps_the_newest_duration_and_size():
    buf = SnapshotBuffer(max_duration_ns=1_000, max_bytes=0)
    for t in range(0, 3_000, 100):
        buf.append("/a", t, b"xx")
    kept = buf.take()
    assert [t for _, t, _ in kept] == list(range(1_900, 3_000, 100))  # >= newest - 1000
    assert len(buf) == 0 and buf.bytes == 0 and buf.dropped == 19
    sized = SnapshotBuffer(max_duration_ns=10**9, max_bytes=5)
    for t, data in enumerate([b"aa", b"bb", b"cc", b"dddddd"]):
        sized.append("/b", t, data)
    assert [d for _, _, d in sized.take()] == [b"dddddd"]  # the newest stays, even alone
    late = SnapshotBuffer(max_duration_ns=100)
    for t in (500, 1_000, 450, 1_200):  # arrival order: a late stamp goes when it is oldest
        late.append("/c", t, b"")
    assert [t for _, t, _ in late.take()] == [1_200]
    with pytest.raises(ValueError, match="max_cache_duration must be positive"):
        SnapshotBuffer(0)


def test_info_reads_the_lost_counts_and_ignores_foreign_ones(tmp_path):
    writer = BagWriter(tmp_path / "b")
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_msgs/msg/String")
    writer.add_topic(TopicSpec("/s", "std_msgs/msg/String", text, rihs01))
    writer.write("/s", 1, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00")
    writer.lost["/s"] = 7
    writer.close()
    summary = summarize(tmp_path / "b")
    assert summary.lost == {"/s": 7}
    assert "Lost while recording (gaps in the publishers' sequence numbers): /s 7" in \
        format_summary(summary)
    meta_path = tmp_path / "b" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["custom_data"]["lost_messages"] = "not json"
    meta_path.write_text(yaml.safe_dump(meta))
    assert summarize(tmp_path / "b").lost == {}


def test_selection_takes_service_events_as_asked():
    some = TopicSelection.of([], "", False, services=["trajectory_publisher/start"])
    assert some.wants("/trajectory_publisher/start/_service_event")
    assert not some.wants("/sim_node/estop/_service_event")
    every = TopicSelection.of([], "", True, exclude=".*/estop/.*", all_services=True)
    assert every.wants("/trajectory_publisher/stop/_service_event")
    assert not every.wants("/sim_node/estop/_service_event")  # exclude wins
    assert not TopicSelection.of([], "", True).wants("/x/_service_event")  # hidden: not by all
    assert "every service's events" in every.describe()


def test_service_event_definitions_are_the_srv_text_with_their_messages():
    """As rosbag2 stores a service event topic's type: the .srv text (and, like a message's,
    the definitions it uses), the hash rosidl wrote for the _Event type."""
    defs = MessageDefinitions()
    text, rihs01 = defs.get("std_srvs/srv/Trigger_Event")
    srv = find_interface_file("std_srvs/srv/Trigger", ".srv")
    assert srv is not None and text == srv.read_text()
    hashes = json.loads(srv.with_suffix(".json").read_text())["type_hashes"]
    assert rihs01 == next(h["hash_string"] for h in hashes
                          if h["type_name"] == "std_srvs/srv/Trigger_Event")
    seek, _ = defs.get("cdpr_msgs/srv/Seek_Event")
    assert "builtin_interfaces/Time time\n---\nbool success" in seek
    assert seek.endswith("=" * 80 + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
    with pytest.raises(BagError, match="no installed .srv definition for nope_srvs/srv/X"):
        defs.get("nope_srvs/srv/X_Event")


def test_sequence_gaps_count_lost_messages_per_publisher():
    from cdpr_ros.bags.lost import SequenceGaps

    gaps = SequenceGaps()
    one = lambda: 1  # noqa: E731
    assert [gaps.observe("/a", s, one) for s in (1, 2, 3, 7, 8, 10)] == [0, 0, 0, 3, 0, 1]
    assert gaps.lost == {"/a": 4}
    # a restarted publisher starts again at 1: nothing lost, counting goes on from there
    assert [gaps.observe("/a", s, one) for s in (1, 2, 4)] == [0, 0, 1]
    assert gaps.observe("/a", 4, one) == 0  # the same number again: nothing lost
    # two publishers interleave their numbers: not counted while both are there
    two = lambda: 2  # noqa: E731
    assert [gaps.observe("/b", s, two) for s in (1, 40, 2, 41, 3)] == [0] * 5
    assert "/b" not in gaps.lost and gaps.uncounted() == ["/b"]
    gaps.publishers("/b", 1)  # one left: counted again from its next message
    assert [gaps.observe("/b", s, one) for s in (50, 51, 53)] == [0, 0, 1]
    assert gaps.uncounted() == [] and gaps.lost["/b"] == 1
    assert gaps.observe("/c", 0, one) == 0 and "/c" not in gaps.lost  # not numbered
