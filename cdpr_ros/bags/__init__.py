"""rosbag2 bags through `rosbags`, no rclpy needed: open and inspect, read, write rolling splits.

Bags written here are rosbag2 format version 9 (MCAP or sqlite3) with every type's full
message definition and the publishers' QoS, so `ros2 bag`, the mcap tools, Foxglove and
PlotJuggler open them, and a reader without our packages can decode them.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import shutil
import sqlite3
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Connection, MessageDefinitionFormat, Qos, QosTime
from rosbags.interfaces import QosDurability as Durability
from rosbags.interfaces import QosHistory as History
from rosbags.interfaces import QosLiveliness as Liveliness
from rosbags.interfaces import QosReliability as Reliability
from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "zstd")
SUFFIXES = {"mcap": ".mcap", "sqlite3": ".db3"}
ACTIVE_DIR = ".active"  # the split being written lives here until it is closed
EMPTY_START = 2**63 - 1  # rosbag2's starting_time of a bag without messages


class BagError(RuntimeError):
    """A bag that cannot be read or written; the message is one line, for the user."""


# --------------------------------------------------------------------------------------------
# Message definitions and types
# --------------------------------------------------------------------------------------------

def interface_prefixes() -> list[Path]:
    """Install prefixes holding share/<pkg>/msg: AMENT_PREFIX_PATH, then this Python's prefix
    (the ros-jazzy-* wheels install into the venv without setting AMENT_PREFIX_PATH)."""
    env = os.environ.get("AMENT_PREFIX_PATH", "")
    prefixes = [Path(p) for p in env.split(os.pathsep) if p]
    return [*prefixes, Path(sys.prefix)]


def find_interface_file(msgtype: str, suffix: str = ".msg",
                        prefixes: Sequence[Path] | None = None) -> Path | None:
    """share/<pkg>/<msg|srv>/<Type><suffix> of an installed type ``pkg/msg/Type``."""
    pkg, kind, name = split_type(msgtype)
    for prefix in interface_prefixes() if prefixes is None else prefixes:
        path = prefix / "share" / pkg / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise BagError(f"not a ROS 2 type name (pkg/msg/Type): {msgtype!r}")
    return parts[0], parts[1], parts[2]


def import_message_class(msgtype: str) -> type | None:
    """The generated Python class of ``pkg/msg/Type`` (or ``pkg/srv/Type_Event``), or None."""
    try:
        pkg, kind, name = split_type(msgtype)
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (BagError, ImportError, AttributeError, ValueError):
        return None
    return cls if hasattr(cls, "get_fields_and_field_types") else None


class MessageDefinitions:
    """Full ros2msg definitions and RIHS01 hashes of installed types, from their .msg files.

    The .msg texts (and those of every nested type) are registered in an empty rosbags
    typestore; `generate_msgdef` then gives the concatenated definition rosbag2 stores. The hash
    is rosidl's (share/<pkg>/msg/<Type>.json) where installed, else rosbags' own.
    """

    def __init__(self, prefixes: Sequence[Path] | None = None) -> None:
        self.prefixes = list(interface_prefixes() if prefixes is None else prefixes)
        self.typestore = get_typestore(Stores.EMPTY)
        self._cache: dict[str, tuple[str, str]] = {}

    def get(self, msgtype: str) -> tuple[str, str]:
        """(definition text, RIHS01 hash) of ``msgtype``; BagError if a .msg file is missing."""
        if msgtype not in self._cache:
            pending: dict[str, Any] = {}
            self._collect(msgtype, pending)
            if pending:
                self.typestore.register(pending)
            text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._cache[msgtype] = (text, self._rihs01(msgtype))
        return self._cache[msgtype]

    def _collect(self, msgtype: str, pending: dict[str, Any]) -> None:
        if msgtype in self.typestore.fielddefs or msgtype in pending:
            return
        path = find_interface_file(msgtype, ".msg", self.prefixes)
        if path is None:
            raise BagError(f"no installed .msg definition for {msgtype}")
        try:
            types = get_types_from_msg(path.read_text(encoding="utf-8"), msgtype)
        except Exception as exc:  # rosbags' parser raises several kinds
            raise BagError(f"cannot parse {path}: {exc}") from None
        pending.update(types)
        for _, desc in types[msgtype][1]:
            for nested in _nested_types(desc):
                self._collect(nested, pending)

    def _rihs01(self, msgtype: str) -> str:
        path = find_interface_file(msgtype, ".json", self.prefixes)
        if path is not None:
            try:
                hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
                for entry in hashes:
                    if entry["type_name"] == msgtype:
                        return str(entry["hash_string"])
            except (OSError, ValueError, KeyError, TypeError):
                pass
        return self.typestore.hash_rihs01(msgtype)


def _nested_types(desc: Any) -> list[str]:
    kind, arg = desc
    if kind == Nodetype.NAME:
        return [arg]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _nested_types(arg[0])
    return []


# --------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------

def _qos_time(duration: Any) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def qos_from_profile(profile: Any) -> Qos:
    """rosbags Qos of an rclpy QoSProfile (duck-typed: rclpy's enums are rmw's integers)."""
    return Qos(
        History(int(profile.history)), int(profile.depth),
        Reliability(int(profile.reliability)), Durability(int(profile.durability)),
        _qos_time(profile.deadline), _qos_time(profile.lifespan),
        Liveliness(int(profile.liveliness)), _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


def describe_qos(qos: Qos) -> str:
    return f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

class BagReader:
    """An open rosbag2 bag: a folder (metadata versions 4 to 9, MCAP or sqlite3, split or not),
    or a single .mcap / .db3 file without metadata.yaml. Every failure is a one-line BagError.

    Nothing is written beside the bag: rosbags opens sqlite3 files with ``immutable=1``, so a
    WAL-mode .db3 gets no -wal/-shm files. A bag that has a non-empty -wal file beside it (a
    crashed WAL-mode recording) is copied to a temp dir and checkpointed there first, since
    ``immutable`` would ignore the frames in the WAL.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        source = self._resolve(self.path)
        if _has_wal(source):
            source = self._checkpointed_copy(source)
        try:
            self.reader = Reader(source)
            self.reader.open()
        except Exception as exc:
            self._cleanup()
            raise BagError(f"cannot read bag {self.path}: {_oneline(exc)}") from None

    @staticmethod
    def _resolve(path: Path) -> Path:
        if not path.exists():
            raise BagError(f"no such bag: {path}")
        if path.is_dir() and not (path / "metadata.yaml").exists():
            files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
            if len(files) == 1:
                return files[0]
            raise BagError(f"{path} has no metadata.yaml and {len(files)} storage files; "
                           "give one .mcap/.db3 file instead")
        if path.is_file() and path.suffix not in (".mcap", ".db3"):
            raise BagError(f"not a bag: {path} (expected a bag folder, a .mcap or a .db3 file)")
        return path

    def _checkpointed_copy(self, source: Path) -> Path:
        self._tmp = tempfile.TemporaryDirectory(prefix="cdpr-bag-")
        dest = Path(self._tmp.name) / source.name
        try:
            if source.is_dir():
                shutil.copytree(source, dest)
            else:
                for sibling in source.parent.glob(source.name + "*"):
                    shutil.copy2(sibling, dest.parent / sibling.name)
            for db in [dest] if dest.is_file() else dest.glob("*.db3"):
                with sqlite3.connect(db) as conn:
                    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                conn.close()
        except (OSError, sqlite3.Error) as exc:
            self._cleanup()
            raise BagError(f"cannot recover the WAL of {source}: {_oneline(exc)}") from None
        return dest

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    @property
    def connections(self) -> list[Connection]:
        return list(self.reader.connections)

    def storages(self) -> list[Any]:
        """The storage file readers (one per split file)."""
        storage = self.reader.storage
        return list(getattr(storage, "storages", None) or [storage])

    def bounds(self) -> tuple[int, int] | None:
        """(first, last) stored time stamps in ns, from the files themselves (metadata.yaml's
        starting_time/duration are not always right); None for a bag without messages."""
        spans = [(m.start_time, m.end_time - 1) for m in (s.metadata for s in self.storages())
                 if m.message_count]
        if not spans:
            return None
        return min(s for s, _ in spans), max(e for _, e in spans)

    def messages(self, connections: Sequence[Connection] = (), start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """Messages in storage order (file by file, by time stamp in each), as `ros2 bag play`."""
        try:
            for conn, stamp, data in self.reader.messages(connections, start, stop):
                yield conn, stamp, bytes(data)
        except Exception as exc:
            raise BagError(f"cannot read messages from {self.path}: {_oneline(exc)}") from None

    def close(self) -> None:
        try:
            if self.reader.is_open:
                self.reader.close()
        finally:
            self._cleanup()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def _has_wal(path: Path) -> bool:
    dbs = [path] if path.is_file() else list(path.glob("*.db3"))
    return any((wal := db.with_name(db.name + "-wal")).exists() and wal.stat().st_size > 0
               for db in dbs)


def _oneline(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


@dataclass
class TopicSummary:
    name: str
    msgtype: str
    count: int
    definition: str  # 'ros2msg', 'ros2idl' or 'none'
    qos: list[str]


@dataclass
class BagSummary:
    path: str
    storage: str
    files: list[str]
    version: int | None
    ros_distro: str | None
    compression: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: list[TopicSummary] = field(default_factory=list)
    incomplete: list[str] = field(default_factory=list)
    unlisted: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else \
            (self.end_ns - self.start_ns) / 1e9


def summarize(path: str | Path) -> BagSummary:
    """What `cdpr-bag info` prints: topics, types, counts, time span, storage, definitions."""
    path = Path(path)
    with BagReader(path) as bag:
        files = [Path(str(s.path)).name for s in bag.storages()]
        meta = _read_metadata(path) if path.is_dir() else {}
        storage = meta.get("storage_identifier") or (
            "mcap" if files and files[0].endswith(".mcap") else "sqlite3")
        mode = bag.reader.compression_mode or ""
        chunk = _mcap_chunk_compression(bag) if storage == "mcap" else ""
        compression = ", ".join(x for x in (
            f"{bag.reader.compression_format} ({mode})" if mode else "",
            f"{chunk} (mcap chunks)" if chunk else "") if x) or "none"
        bounds = bag.bounds()
        topics: dict[str, TopicSummary] = {}
        for conn in bag.connections:
            fmt = conn.msgdef.format
            definition = {MessageDefinitionFormat.MSG: "ros2msg",
                          MessageDefinitionFormat.IDL: "ros2idl"}.get(fmt, "none")
            qos = [describe_qos(q) for q in getattr(conn.ext, "offered_qos_profiles", [])]
            if conn.topic in topics:
                topics[conn.topic].count += conn.msgcount
            else:
                topics[conn.topic] = TopicSummary(conn.topic, conn.msgtype, conn.msgcount,
                                                  definition, qos)
        active = path / ACTIVE_DIR if path.is_dir() else None
        incomplete = sorted(str(p.relative_to(path)) for p in active.glob("*/*")
                            if p.suffix in (".mcap", ".db3")) if active and active.is_dir() else []
        return BagSummary(
            path=str(path), storage=storage, files=files, version=meta.get("version"),
            ros_distro=bag.reader.ros_distro or None, compression=compression,
            message_count=sum(t.count for t in topics.values()),
            start_ns=bounds[0] if bounds else None, end_ns=bounds[1] if bounds else None,
            topics=sorted(topics.values(), key=lambda t: t.name), incomplete=incomplete,
            unlisted=sorted(p.name for p in split_files(path) if p.name not in files)
            if path.is_dir() and meta else [],
        )


def _read_metadata(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        return dict(data["rosbag2_bagfile_information"])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}


def _mcap_chunk_compression(bag: BagReader) -> str:
    names = {getattr(c, "compression", "") for s in bag.storages()
             for c in getattr(s, "chunks", [])}
    return ",".join(sorted(n for n in names if n))


def format_summary(summary: BagSummary) -> str:
    def stamp(ns: int | None) -> str:
        return "-" if ns is None else f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"

    lines = [
        f"Path:         {summary.path}",
        f"Storage:      {summary.storage}, {len(summary.files)} file(s): "
        + ", ".join(summary.files),
        f"Version:      {summary.version if summary.version is not None else '-'}"
        f"  (ros_distro: {summary.ros_distro or '-'})",
        f"Compression:  {summary.compression}",
        f"Duration:     {summary.duration_s:.3f} s",
        f"Start / end:  {stamp(summary.start_ns)} / {stamp(summary.end_ns)}",
        f"Messages:     {summary.message_count}",
        f"Topics:       {len(summary.topics)}",
    ]
    width = max((len(t.name) for t in summary.topics), default=0)
    twidth = max((len(t.msgtype) for t in summary.topics), default=0)
    for t in summary.topics:
        qos = ",".join(sorted(set(t.qos))) or "-"
        lines.append(f"  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count:>8} msgs  "
                     f"definition: {t.definition}  qos: {qos}")
    missing = [t.name for t in summary.topics if t.definition == "none"]
    if missing:
        lines.append(f"No message definition stored for: {', '.join(missing)}")
    if summary.unlisted:
        lines.append("Complete split(s) missing from metadata.yaml (run `cdpr-bag reindex`): "
                     + ", ".join(summary.unlisted))
    if summary.incomplete:
        lines.append("Incomplete split(s), not part of the bag: " + ", ".join(summary.incomplete))
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: its type, full definition and hash, and the offered QoS."""

    topic: str
    msgtype: str
    msgdef: str
    rihs01: str
    qos: tuple[Qos, ...] = ()


class BagWriter:
    """A rosbag2 v9 bag folder written as rolling splits, like `ros2 bag record`'s.

    Split k is written by a rosbags Writer under ``<path>/.active/<name>_<k>/``; when it is
    closed (max_duration, max_size, `split()` or `close()`), its file moves to
    ``<path>/<name>_<k>.mcap`` (or .db3) and ``<path>/metadata.yaml`` is rewritten (atomically)
    to list every closed split. So at any moment the folder is a complete, readable bag of all
    closed splits; a kill -9 loses only the split being written (rosbags writes the MCAP index,
    the sqlite3 commit and the metadata only on close).
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", compression: str = "none",
                 max_duration_ns: int = 0, max_size: int = 0,
                 custom_data: dict[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}, "
                           f"got {compression!r}")
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            raise BagError(f"{self.path} exists already; refusing to overwrite a bag")
        self.storage = storage
        self.compression = compression
        self.max_duration_ns = max(0, int(max_duration_ns))
        self.max_size = max(0, int(max_size))
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, TopicSpec] = {}
        self.closed_files: list[Path] = []
        self.message_count = 0
        self._meta: dict[str, Any] | None = None
        self._index = 0
        self._writer: Writer | None = None
        self._conns: dict[str, Any] = {}
        self._split_first: int | None = None
        self._split_count = 0
        self._split_bytes = 0
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"cannot create {self.path}: {_oneline(exc)}") from None
        self._open_split()

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def split_index(self) -> int:
        return self._index

    def add_topic(self, spec: TopicSpec) -> None:
        """Record ``spec.topic`` from now on (in this split and every later one)."""
        if spec.topic in self.topics:
            raise BagError(f"topic {spec.topic} is already recorded")
        self.topics[spec.topic] = spec
        self._add_connection(spec)

    def write(self, topic: str, stamp: int, data: bytes) -> Path | None:
        """Store one serialized message; returns the split file it closed, if any."""
        closed = self.split() if self.split_due(stamp) else None
        assert self._writer is not None
        try:
            self._writer.write(self._conns[topic], stamp, data)
        except KeyError:
            raise BagError(f"topic {topic} was not added to the bag") from None
        except Exception as exc:
            raise BagError(f"cannot write to {self.path}: {_oneline(exc)}") from None
        self.message_count += 1
        self._split_count += 1
        self._split_bytes += len(data)
        if self._split_first is None:
            self._split_first = stamp
        if self.max_size and self._split_bytes >= self.max_size:
            closed = self.split()
        return closed

    def split_due(self, now_ns: int) -> bool:
        """The open split holds messages and its first one is max_duration old."""
        return bool(self.max_duration_ns and self._split_count and self._split_first is not None
                    and now_ns - self._split_first >= self.max_duration_ns)

    def split(self) -> Path:
        """Close the open split (complete file, listed in metadata.yaml) and open the next."""
        closed = self._close_split()
        self._index += 1
        self._open_split()
        return closed

    def close(self) -> None:
        """Close the open split; an empty trailing split is dropped unless it is the only one."""
        if self._writer is None:
            return
        if self._split_count == 0 and self.closed_files:
            writer, self._writer = self._writer, None
            writer.abort()
            shutil.rmtree(writer.path, ignore_errors=True)
        else:
            self._close_split()
        self._remove_active_dir()

    # ----------------------------------------------------------------------------------------

    def _active_path(self) -> Path:
        return self.path / ACTIVE_DIR / f"{self.name}_{self._index}"

    def _open_split(self) -> None:
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(self._active_path(), version=9, storage_plugin=plugin)
        if self.compression == "zstd":
            # MCAP: zstd chunks (any MCAP reader decodes them); sqlite3: rosbag2's per-message
            # zstd (compression_mode: message), which `ros2 bag` reads too.
            mode = CompressionMode.STORAGE if self.storage == "mcap" else CompressionMode.MESSAGE
            writer.set_compression(mode, CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        try:
            writer.open()
        except Exception as exc:
            raise BagError(f"cannot open split in {self.path}: {_oneline(exc)}") from None
        self._writer = writer
        self._conns = {}
        self._split_first = None
        self._split_count = 0
        self._split_bytes = 0
        for spec in self.topics.values():
            self._add_connection(spec)

    def _add_connection(self, spec: TopicSpec) -> None:
        assert self._writer is not None
        try:
            self._conns[spec.topic] = self._writer.add_connection(
                spec.topic, spec.msgtype, msgdef=spec.msgdef, rihs01=spec.rihs01,
                offered_qos_profiles=list(spec.qos))
        except Exception as exc:
            raise BagError(f"cannot add {spec.topic} to {self.path}: {_oneline(exc)}") from None

    def _close_split(self) -> Path:
        writer, self._writer = self._writer, None
        assert writer is not None
        try:
            writer.close()
            split_meta = yaml.safe_load(writer.metapath.read_text(encoding="utf-8"))
            info = split_meta["rosbag2_bagfile_information"]
            fname = info["relative_file_paths"][0]
            dest = self.path / fname
            _fsync(writer.path / fname)
            os.replace(writer.path / fname, dest)
            writer.metapath.unlink()
            writer.path.rmdir()
            self._merge(info)
            self._write_metadata()
        except Exception as exc:
            raise BagError(f"cannot close split of {self.path}: {_oneline(exc)}") from None
        self.closed_files.append(dest)
        return dest

    def _merge(self, info: dict[str, Any]) -> None:
        if self._meta is None:
            self._meta = {**info, "relative_file_paths": [], "files": [],
                          "topics_with_message_count": [], "message_count": 0}
        meta = self._meta
        meta["relative_file_paths"].extend(info["relative_file_paths"])
        meta["files"].extend(info["files"])
        meta["message_count"] += info["message_count"]
        topics = {(t["topic_metadata"]["name"], t["topic_metadata"]["type"]): t
                  for t in meta["topics_with_message_count"]}
        for entry in info["topics_with_message_count"]:
            key = (entry["topic_metadata"]["name"], entry["topic_metadata"]["type"])
            if key in topics:
                topics[key]["message_count"] += entry["message_count"]
            else:
                meta["topics_with_message_count"].append(entry)
        spans = [(f["starting_time"]["nanoseconds_since_epoch"], f["duration"]["nanoseconds"])
                 for f in meta["files"] if f["message_count"]]
        start = min((s for s, _ in spans), default=EMPTY_START)
        end = max((s + d for s, d in spans), default=start)
        meta["starting_time"] = {"nanoseconds_since_epoch": start}
        meta["duration"] = {"nanoseconds": end - start if spans else 0}

    def _write_metadata(self) -> None:
        _write_yaml_atomically(self.path / "metadata.yaml",
                               {"rosbag2_bagfile_information": self._meta})

    def _remove_active_dir(self) -> None:
        active = self.path / ACTIVE_DIR
        if active.is_dir() and not any(active.iterdir()):
            active.rmdir()


def split_files(path: Path) -> list[Path]:
    """The storage files directly in a bag folder, in split order (``<name>_<k>``)."""
    def key(p: Path) -> tuple[int, str]:
        match = re.search(r"_(\d+)$", p.stem)
        return (int(match.group(1)) if match else -1, p.name)

    return sorted((p for p in path.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file()),
                  key=key)


def reindex(path: str | Path) -> dict[str, Any]:
    """Rewrite ``<path>/metadata.yaml`` from the complete storage files in the folder.

    The recovery for a recorder killed while it closed a split (the split file is complete but
    not yet listed) or a lost metadata.yaml. Files that cannot be read (a truncated split) are
    an error; the open split of a killed recorder is under .active/ and is not looked at.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"not a bag folder: {path}")
    files = split_files(path)
    if not files:
        raise BagError(f"no .mcap or .db3 files in {path}")
    kinds = {p.suffix for p in files}
    if len(kinds) > 1:
        raise BagError(f"{path} mixes .mcap and .db3 files")
    old = _read_metadata(path) if (path / "metadata.yaml").exists() else {}
    topics: dict[tuple[str, str], dict[str, Any]] = {}
    entries = []
    for file in files:
        counts: dict[int, int] = {}
        with BagReader(file) as bag:
            for conn, _, _ in bag.messages():
                counts[conn.id] = counts.get(conn.id, 0) + 1
            for conn in bag.connections:
                key = (conn.topic, conn.msgtype)
                if key not in topics:
                    qos = list(getattr(conn.ext, "offered_qos_profiles", []))
                    topics[key] = {"topic_metadata": {
                        "name": conn.topic, "type": conn.msgtype, "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(qos),
                        "type_description_hash": conn.digest or _hash_of(conn)},
                        "message_count": 0}
                topics[key]["message_count"] += counts.get(conn.id, 0)
            bounds = bag.bounds()
        count = sum(counts.values())
        start, end = bounds if bounds else (EMPTY_START, EMPTY_START)
        entries.append({"path": file.name, "starting_time": {"nanoseconds_since_epoch": start},
                        "duration": {"nanoseconds": end - start}, "message_count": count})
    spans = [(e["starting_time"]["nanoseconds_since_epoch"], e["duration"]["nanoseconds"])
             for e in entries if e["message_count"]]
    start = min((s for s, _ in spans), default=EMPTY_START)
    end = max((s + d for s, d in spans), default=start)
    info = {
        "version": 9, "storage_identifier": "mcap" if ".mcap" in kinds else "sqlite3",
        "duration": {"nanoseconds": end - start}, "starting_time": {"nanoseconds_since_epoch":
                                                                    start},
        "message_count": sum(e["message_count"] for e in entries),
        "topics_with_message_count": list(topics.values()),
        "compression_format": old.get("compression_format", ""),
        "compression_mode": old.get("compression_mode", ""),
        "relative_file_paths": [e["path"] for e in entries], "files": entries,
        "custom_data": old.get("custom_data"), "ros_distro": old.get("ros_distro") or "rosbags",
    }
    _write_yaml_atomically(path / "metadata.yaml", {"rosbag2_bagfile_information": info})
    (path / "metadata.yaml.tmp").unlink(missing_ok=True)
    return info


def _hash_of(conn: Connection) -> str:
    if conn.msgdef.format != MessageDefinitionFormat.MSG:
        return ""
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        return store.hash_rihs01(conn.msgtype)
    except Exception:  # an unparsable definition: no hash rather than no bag
        return ""


def _write_yaml_atomically(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(yaml.safe_dump(data, sort_keys=False, default_flow_style=False))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def is_hidden_topic(name: str) -> bool:
    """ROS hides names with a token starting with '_' (e.g. service event topics)."""
    return any(part.startswith("_") for part in name.split("/"))


def absolute_topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def compile_regex(pattern: str) -> re.Pattern[str] | None:
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error as exc:
        raise BagError(f"invalid regex {pattern!r}: {exc}") from None
