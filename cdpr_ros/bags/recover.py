"""Salvaging the unfinished split of a killed recorder, or a cut storage file (`cdpr-bag
recover`), as `mcap recover` does: what can be read goes into a new, complete file (summary
and index), written by a rosbags Writer like any closed split.

MCAP: records are read with the `mcap` package's stream reader up to the first one that is
cut or broken; a chunk counts only when whole, so a file cut at any byte gives every chunk
completed before the cut (BagWriter completes one at least every flush_period). sqlite3:
SQLite keeps every transaction committed before a crash (BagWriter's splits are in WAL mode
and commit every flush_period); BagReader checkpoints a copy, and its rows are copied.
"""

from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Chunk, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import Connection, ConnectionExtRosbag2
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.metadata import parse_qos

from cdpr_ros.bags.definitions import definition_hash
from cdpr_ros.bags.errors import BagError, oneline
from cdpr_ros.bags.metadata import ACTIVE_DIR, STORAGE_SUFFIXES, read_metadata, split_files
from cdpr_ros.bags.reader import BagReader
from cdpr_ros.bags.reindex import reindex
from cdpr_ros.bags.writer import LOCK_FILE, fsync_file, lock_active, unlock_active

RECOVERING = ".recovering"  # suffix of the temp folder a salvaged split is written in


@dataclass(frozen=True)
class Salvaged:
    """One storage file salvaged: from where, to where, what it kept, why reading stopped."""

    source: Path
    dest: Path | None  # None: nothing worth keeping (no message, and other splits exist)
    messages: int
    stopped: str  # '' if the file was read to its end; else where and why reading stopped


def recover_bag(path: str | Path) -> tuple[list[Salvaged], dict[str, Any]]:
    """Salvage each unfinished split under ``<path>/.active/`` into the folder (as the file
    its recorder would have closed), then rewrite metadata.yaml from all the split files
    (`reindex`, which also lists a complete split a kill left unlisted). Returns what was
    salvaged and the new metadata."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"not a bag folder: {path}")
    active = path / ACTIVE_DIR
    done: list[Salvaged] = []
    if active.is_dir():
        fd = lock_active(path)
        try:
            hashes = _known_hashes(path)
            for split in sorted(p for p in active.iterdir() if p.name != LOCK_FILE):
                files = [p for p in split.iterdir() if p.suffix in STORAGE_SUFFIXES] \
                    if split.is_dir() else []
                if len(files) > 1:
                    raise BagError(f"{split} holds {len(files)} storage files; expected one")
                if files and not (path / files[0].name).exists():
                    done.append(_salvage(files[0], path / files[0].name, hashes=hashes,
                                         keep_empty=not split_files(path)))
                # else: the recorder's close (or a recover) got the file there already
                shutil.rmtree(split) if split.is_dir() else split.unlink()
        finally:
            unlock_active(path, fd)
    return done, reindex(path)


def recover_file(path: str | Path, output: str | Path | None = None) -> Salvaged:
    """Salvage one cut .mcap / .db3 file into ``output`` (default: ``<stem>_recovered`` beside
    it, with the same suffix); the file itself is not changed."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"no such bag folder or file: {path}")
    if not path.is_file() or path.suffix not in STORAGE_SUFFIXES:
        raise BagError(f"not a .mcap or .db3 file: {path}")
    dest = Path(output) if output is not None else \
        path.with_name(f"{path.stem}_recovered{path.suffix}")
    if dest.suffix != path.suffix:
        raise BagError(f"the output must end in {path.suffix} like its source, got {dest}")
    if dest.exists():
        raise BagError(f"{dest} exists already; refusing to overwrite it")
    return _salvage(path, dest, hashes={}, keep_empty=True)


def _known_hashes(path: Path) -> dict[tuple[str, str], str]:
    """(topic, type) -> type_description_hash, as the bag's metadata.yaml lists them."""
    hashes: dict[tuple[str, str], str] = {}
    for entry in read_metadata(path).get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata") or {}
        if meta.get("type_description_hash"):
            hashes[(str(meta.get("name")), str(meta.get("type")))] = \
                str(meta["type_description_hash"])
    return hashes


def _salvage(source: Path, dest: Path, *, hashes: dict[tuple[str, str], str],
             keep_empty: bool) -> Salvaged:
    """What can be read of ``source``, written as the complete storage file ``dest``."""
    tmp = dest.with_name(f".{dest.stem}{RECOVERING}")
    shutil.rmtree(tmp, ignore_errors=True)
    copy = _McapCopy(source, tmp, hashes) if source.suffix == ".mcap" else \
        _Sqlite3Copy(source, tmp, hashes)
    try:
        count = copy.run()
        if count == 0 and not keep_empty:
            copy.abort()
            return Salvaged(source, None, 0, copy.stopped)
        written = copy.close()
        fsync_file(written)
        os.replace(written, dest)
    except Exception as exc:
        copy.abort()
        if isinstance(exc, BagError):
            raise
        raise BagError(f"cannot recover {source}: {oneline(exc)}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return Salvaged(source, dest, count, copy.stopped)


class _Copy:
    """The salvaged split's rosbags Writer (opened when first needed)."""

    plugin = StoragePlugin.MCAP

    def __init__(self, source: Path, tmp: Path, hashes: dict[tuple[str, str], str]) -> None:
        self.source = source
        self.tmp = tmp
        self.hashes = hashes
        self.writer: Writer | None = None
        self.compression = CompressionMode.NONE
        self.stopped = ""

    def run(self) -> int:
        """Copy what can be read; returns the number of messages."""
        raise NotImplementedError

    def open(self) -> Writer:
        if self.writer is None:
            writer = Writer(self.tmp, version=9, storage_plugin=self.plugin)
            writer.set_compression(self.compression, CompressionFormat.ZSTD)
            writer.open()
            self.writer = writer
        return self.writer

    def connect(self, topic: str, msgtype: str, msgdef: str, digest: str, encoding: str,
                qos: Any) -> Connection:
        digest = digest or self.hashes.get((topic, msgtype)) or definition_hash(msgtype, msgdef)
        if not digest:
            raise BagError(f"{self.source}: no type hash for {msgtype} on {topic}, and its "
                           "stored definition cannot be parsed to make one")
        return self.open().add_connection(topic, msgtype, msgdef=msgdef, rihs01=digest,
                                          serialization_format=encoding,
                                          offered_qos_profiles=qos)

    def close(self) -> Path:
        """Finish the file (summary, index); returns where rosbags wrote it."""
        writer = self.open()
        assert writer.storage is not None
        written = Path(writer.storage.path)
        writer.close()
        return written

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.abort()
            self.writer = None


class _McapCopy(_Copy):
    """The messages of an MCAP file's complete records, up to the first cut or broken one."""

    def run(self) -> int:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        conns: dict[int, Connection] = {}
        count = 0
        with self.source.open("rb") as fh:
            for record in self._records(fh):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    cid = record.channel_id
                    if cid not in conns:
                        conns[cid] = self._connection(cid, channels, schemas)
                    self.open().write(conns[cid], record.log_time, record.data)
                    count += 1
        for cid in channels.keys() - conns.keys():  # topics with no message stay listed
            conns[cid] = self._connection(cid, channels, schemas)
        return count

    def _records(self, fh: IO[bytes]) -> Iterator[McapRecord]:
        """The file's records, chunks opened, up to the first that cannot be read whole
        (`stopped` says where and why)."""
        records = StreamReader(fh, emit_chunks=True, validate_crcs=True).records
        while True:
            good = fh.tell()
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) \
                    else [record]
            except StopIteration:
                return
            except Exception as exc:  # whatever a cut or a broken record makes it raise
                size = os.fstat(fh.fileno()).st_size
                self.stopped = (
                    f"it ends at byte {good} without its summary (never closed)"
                    if good == size and isinstance(exc, EndOfFile) else
                    f"kept the records before byte {good} of {size}; the next one is "
                    + ("cut" if isinstance(exc, EndOfFile | struct.error)
                       else f"broken: {oneline(exc)}"))
                return
            if isinstance(record, Chunk) and self.writer is None and record.compression:
                if record.compression != "zstd":
                    raise BagError(f"{self.source}: {record.compression} chunks; rosbags "
                                   "writes only zstd ones")
                self.compression = CompressionMode.STORAGE  # as the recorder wrote them
            yield from inner

    def _connection(self, cid: int, channels: dict[int, Channel],
                    schemas: dict[int, Schema]) -> Connection:
        channel = channels.get(cid)
        if channel is None or channel.schema_id not in schemas:
            raise BagError(f"{self.source}: a message on channel {cid} comes before its "
                           "channel or schema record: not a rosbag2 MCAP file")
        schema = schemas[channel.schema_id]
        if schema.encoding not in ("ros2msg", "ros2idl"):
            raise BagError(f"{self.source}: schema {schema.name} is encoded {schema.encoding!r}"
                           ", not ros2msg or ros2idl: not a rosbag2 MCAP file")
        return self.connect(channel.topic, schema.name, schema.data.decode(), "",
                            channel.message_encoding,
                            parse_qos(channel.metadata.get("offered_qos_profiles", "")))


class _Sqlite3Copy(_Copy):
    """Every row of a .db3 that SQLite recovers (BagReader checkpoints a WAL on a copy)."""

    plugin = StoragePlugin.SQLITE3

    def run(self) -> int:
        count = 0
        with BagReader(self.source) as bag:
            conns: dict[int, Connection] = {}
            for conn in bag.connections:
                ext = conn.ext
                assert isinstance(ext, ConnectionExtRosbag2)
                conns[conn.id] = self.connect(conn.topic, conn.msgtype, conn.msgdef.data,
                                              conn.digest, ext.serialization_format,
                                              ext.offered_qos_profiles)
            try:  # the bytes as stored (rosbags' reader of a bare file: zstd frames stay so)
                for conn, stamp, data in bag.reader.messages():
                    self.open().write(conns[conn.id], stamp, data)
                    count += 1
            except Exception as exc:
                raise BagError(f"cannot read {self.source}: {oneline(exc)}") from None
        return count
