"""Writing rosbag2 v9 bags as rolling splits, each closed split complete and listed."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from cdpr_ros.bags.errors import BagError, oneline
from cdpr_ros.bags.metadata import ACTIVE_DIR, time_span, write_metadata

STORAGES = ("mcap", "sqlite3")
LOST_KEY = "lost_messages"  # custom_data: JSON {topic: count} of messages lost (bags.lost)
DROPPED_KEY = "dropped_messages"  # custom_data: JSON {topic: count} the recorder dropped (cache)
COMPRESSIONS = ("none", "zstd")
LOCK_FILE = ".lock"  # in .active/: flock'ed while a BagWriter writes (the kernel drops it at death)
FLUSH_PERIOD = 0.5  # s: the default longest time a written message waits to be put on disk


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
    closed splits.

    The open split is put on disk (and fsynced) at most ``flush_period`` s after a message is
    written (`write()` and `flush_if_due()` check; `flush()` forces it), so a kill -9 or a power
    cut loses only that much of it: MCAP: rosbags keeps the open chunk in memory (it writes a
    chunk when it passes 1 MiB, and the summary only on close), so its pending chunk is closed
    and written then; sqlite3: the split is in WAL mode (as rosbag2's ``resilient`` preset)
    with ``synchronous=FULL`` and its transaction is committed then. The split left under
    ``.active/`` is salvaged by `cdpr-bag recover` (cdpr_ros.bags.recover), which refuses a bag
    still open (the writer holds an flock on ``.active/.lock``); a new BagWriter refuses such a
    folder and names the command. A closed .db3 is back in rollback-journal mode, like any
    rosbags split.

    A topic added with ``repeat=True`` (a transient-local one, ``--repeat-transient-local``)
    has its last message written again at the start of every later split, stamped at the split
    edge (the last stamp written before it), so that each split file is complete on its own
    (a latched setpoint, a mode) and the bag's stamps stay in order.
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", compression: str = "none",
                 max_duration_ns: int = 0, max_size: int = 0, flush_period: float = FLUSH_PERIOD,
                 custom_data: dict[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}, "
                           f"got {compression!r}")
        if not flush_period > 0:
            raise BagError(f"flush_period must be > 0 s, got {flush_period!r}")
        self.path = Path(path)
        if (self.path / ACTIVE_DIR).is_dir():
            raise BagError(f"{self.path} exists already and holds the unfinished split of a "
                           f"killed recorder; `cdpr-bag recover {self.path}` salvages it, then "
                           "record into a new folder")
        if self.path.exists() or self.path.is_symlink():
            raise BagError(f"{self.path} exists already; refusing to overwrite a bag")
        self.storage = storage
        self.compression = compression
        self.max_duration_ns = max(0, int(max_duration_ns))
        self.max_size = max(0, int(max_size))
        self.flush_period = float(flush_period)
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, TopicSpec] = {}
        self.lost: dict[str, int] = {}  # topic -> messages the middleware reported lost
        self.dropped: dict[str, int] = {}  # topic -> messages the recorder dropped (bags.cache)
        self.closed_files: list[Path] = []
        self.message_count = 0
        self._meta: dict[str, Any] | None = None
        self._index = 0
        self._writer: Writer | None = None
        self._conns: dict[str, Any] = {}
        self._split_first: int | None = None
        self._split_count = 0
        self._split_bytes = 0
        self._split_repeats = 0
        self._repeated: dict[str, bytes | None] = {}  # topic -> its last message
        self._last_stamp: int | None = None
        self._unflushed_since: float | None = None  # monotonic time of the oldest unflushed
        try:
            self.path.mkdir(parents=True)
            self._lock: int | None = lock_active(self.path)
        except OSError as exc:
            raise BagError(f"cannot create {self.path}: {oneline(exc)}") from None
        self._open_split()

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def split_index(self) -> int:
        return self._index

    def add_topic(self, spec: TopicSpec, repeat: bool = False) -> None:
        """Record ``spec.topic`` from now on (in this split and every later one); ``repeat``:
        its last message starts every later split too (class docstring)."""
        if spec.topic in self.topics:
            raise BagError(f"topic {spec.topic} is already recorded")
        self._add_connection(spec)
        self.topics[spec.topic] = spec
        if repeat:
            self._repeated[spec.topic] = None

    def write(self, topic: str, stamp: int, data: bytes) -> Path | None:
        """Store one serialized message; returns the split file it closed, if any."""
        closed = self.split() if self.split_due(stamp) else None
        if topic not in self._conns:
            raise BagError(f"topic {topic} was not added to the bag")
        self._put(topic, stamp, data)
        self.message_count += 1
        self._split_count += 1
        self._last_stamp = stamp if self._last_stamp is None else max(self._last_stamp, stamp)
        if topic in self._repeated:
            self._repeated[topic] = data
        self._split_bytes += len(data)
        if self._split_first is None:
            self._split_first = stamp
        if self.max_size and self._split_bytes >= self.max_size:
            closed = self.split()
        self.flush_if_due()
        return closed

    def flush_if_due(self) -> bool:
        """`flush()` if a message has waited ``flush_period`` s; returns whether it did.
        `write()` calls it; call it every few tenths of a second too, or the last messages
        before a pause wait for the next one."""
        if self._unflushed_since is None or \
                time.monotonic() - self._unflushed_since < self.flush_period:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Put every message written so far into the open split's file, on disk (fsync): the
        MCAP chunk pending in memory is closed and written, the sqlite3 transaction committed."""
        storage = self._writer.storage if self._writer is not None else None
        try:
            if isinstance(storage, McapWriter):
                if storage.chunk.msgs:  # a chunk of only schemas waits for its messages
                    storage.close_chunk()
                storage.bio.flush()
                os.fsync(storage.bio.fileno())
            elif isinstance(storage, Sqlite3Writer):
                storage.conn.commit()  # WAL, synchronous=FULL: the commit is on disk
        except Exception as exc:
            raise BagError(f"cannot flush {self.path}: {oneline(exc)}") from None
        self._unflushed_since = None

    def split_due(self, now_ns: int) -> bool:
        """The open split holds messages and its first one is max_duration old."""
        return bool(self.max_duration_ns and self._split_count and self._split_first is not None
                    and now_ns - self._split_first >= self.max_duration_ns)

    def split(self) -> Path:
        """Close the open split (complete file, listed in metadata.yaml) and open the next."""
        closed = self._close_split()
        self._index += 1
        self._open_split()
        self._write_repeats()
        return closed

    def _write_repeats(self) -> None:
        """The repeated topics' last messages, at the start of the split just opened. They do
        not start its duration nor keep it from being dropped when nothing else comes."""
        for topic, data in self._repeated.items():
            if data is None or self._last_stamp is None:
                continue
            self._put(topic, self._last_stamp, data)
            self._split_repeats += 1

    def _open_writer(self) -> Writer:
        """The open split's writer; a BagError once the bag is closed."""
        if self._writer is None:
            raise BagError(f"bag {self.path} is closed")
        return self._writer

    def _put(self, topic: str, stamp: int, data: bytes) -> None:
        writer = self._open_writer()
        try:
            writer.write(self._conns[topic], stamp, data)
        except Exception as exc:
            raise BagError(f"cannot write to {self.path}: {oneline(exc)}") from None
        if self._unflushed_since is None:
            self._unflushed_since = time.monotonic()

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
        if self._lock is not None:
            unlock_active(self.path, self._lock)
            self._lock = None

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
            if isinstance(writer.storage, Sqlite3Writer):  # commits that survive a crash
                writer.storage.conn.execute("PRAGMA journal_mode=WAL")
                writer.storage.conn.execute("PRAGMA synchronous=FULL")
            elif not all(hasattr(writer.storage, a) for a in ("close_chunk", "chunk", "bio")):
                writer.abort()  # flush() needs these of rosbags' McapWriter (0.11)
                raise BagError("this rosbags' MCAP writer cannot close a chunk early; "
                               "install rosbags 0.11")
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"cannot open split in {self.path}: {oneline(exc)}") from None
        self._writer = writer
        self._unflushed_since = None
        self._conns = {}
        self._split_first = None
        self._split_count = 0
        self._split_bytes = 0
        self._split_repeats = 0
        for spec in self.topics.values():
            self._add_connection(spec)

    def _add_connection(self, spec: TopicSpec) -> None:
        writer = self._open_writer()
        try:
            self._conns[spec.topic] = writer.add_connection(
                spec.topic, spec.msgtype, msgdef=spec.msgdef, rihs01=spec.rihs01,
                offered_qos_profiles=list(spec.qos))
        except Exception as exc:
            raise BagError(f"cannot add {spec.topic} to {self.path}: {oneline(exc)}") from None

    def _close_split(self) -> Path:
        writer, self._writer = self._open_writer(), None
        try:
            if isinstance(writer.storage, Sqlite3Writer):  # closed: a plain rollback-journal db
                writer.storage.conn.commit()
                writer.storage.conn.execute("PRAGMA journal_mode=DELETE")
            writer.close()
            split_meta = yaml.safe_load(writer.metapath.read_text(encoding="utf-8"))
            info = split_meta["rosbag2_bagfile_information"]
            fname = info["relative_file_paths"][0]
            dest = self.path / fname
            fsync_file(writer.path / fname)
            os.replace(writer.path / fname, dest)
            writer.metapath.unlink()
            writer.path.rmdir()
            write_metadata(self.path, self._merge(info))
        except Exception as exc:
            raise BagError(f"cannot close split of {self.path}: {oneline(exc)}") from None
        self.closed_files.append(dest)
        self.message_count += self._split_repeats
        return dest

    def _merge(self, info: dict[str, Any]) -> dict[str, Any]:
        """Add a closed split's metadata to the bag's; returns the bag's."""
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
        start, duration = time_span(meta["files"])
        meta["starting_time"] = {"nanoseconds_since_epoch": start}
        meta["duration"] = {"nanoseconds": duration}
        # as of this split's close: the last metadata.yaml has the final counts
        for custom_key, counts in ((LOST_KEY, self.lost), (DROPPED_KEY, self.dropped)):
            if counts:
                custom = dict(meta.get("custom_data") or {})
                custom[custom_key] = json.dumps(dict(sorted(counts.items())))
                meta["custom_data"] = custom
        return meta


def lock_active(path: Path) -> int:
    """Create ``<path>/.active/`` and lock it (an flock on its .lock file, held by the returned
    fd); a BagError if another process holds the lock (a recorder, or a recover)."""
    active = path / ACTIVE_DIR
    active.mkdir(exist_ok=True)
    fd = os.open(active / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise BagError(f"{path} is being written (a recorder or a recover holds "
                       f"{active / LOCK_FILE}); stop it first") from None
    return fd


def unlock_active(path: Path, fd: int) -> None:
    """Drop `lock_active`'s lock, and ``.active/`` if nothing else is left in it."""
    active = path / ACTIVE_DIR
    (active / LOCK_FILE).unlink(missing_ok=True)
    os.close(fd)
    if active.is_dir() and not any(active.iterdir()):
        active.rmdir()


def fsync_file(path: Path) -> None:
    """Put ``path``'s data on disk (os.fsync), for a split that must survive a power cut."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
