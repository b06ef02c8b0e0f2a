"""Reading rosbag2 bags: folders (metadata versions 4 to 9, MCAP or sqlite3, split or not) and
single .mcap / .db3 files, without writing anything beside them."""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import closing
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader

from cdpr_ros.bags.errors import BagError, oneline
from cdpr_ros.bags.metadata import STORAGE_SUFFIXES, read_metadata

MIN_VERSION, MAX_VERSION = 4, 9  # the metadata.yaml versions a bag folder may have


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
            raise BagError(f"cannot read bag {self.path}: {oneline(exc)}") from None

    @staticmethod
    def _resolve(path: Path) -> Path:
        if not path.exists():
            raise BagError(f"no such bag: {path}")
        if path.is_dir() and (path / "metadata.yaml").is_file():
            _check_version(path)
        if path.is_dir() and not (path / "metadata.yaml").exists():
            files = sorted(p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES)
            if len(files) == 1:
                return files[0]
            if not files and (hint := compressed_files_hint(path)):
                raise BagError(hint)
            raise BagError(f"{path} has no metadata.yaml and {len(files)} storage files; "
                           "give one .mcap/.db3 file instead")
        if path.is_file() and path.suffix not in STORAGE_SUFFIXES:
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
            raise BagError(f"cannot recover the WAL of {source}: {oneline(exc)}") from None
        return dest

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    @property
    def ros_distro(self) -> str | None:
        """The ROS distribution that recorded the bag: metadata.yaml's (version 6 and later),
        else the ``schema`` table of its sqlite3 files (Humble records it only there)."""
        distro = getattr(self.reader, "ros_distro", None)
        if distro:
            return str(distro)
        for storage in self.storages():
            path = Path(str(getattr(storage, "path", "")))
            if path.suffix != ".db3" or not path.is_file():
                continue
            try:
                uri = path.resolve().as_uri() + "?immutable=1"  # a relative path has no URI
                with closing(sqlite3.connect(uri, uri=True)) as conn:
                    row = conn.execute("SELECT ros_distro FROM schema").fetchone()
            except sqlite3.Error:  # no schema table (Foxy, Galactic): nothing recorded
                continue
            if row and row[0]:
                return str(row[0])
        return None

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
            raise BagError(f"cannot read messages from {self.path}: {oneline(exc)}") from None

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


def compressed_files_hint(path: Path) -> str | None:
    """What to do with a folder of whole-file zstd splits (``ros2 bag record
    --compression-mode file``) that has lost its metadata.yaml, or None if it has none: only
    a metadata.yaml says they are compressed, and reindexing needs the plain files."""
    zstd = sorted(p.name for p in path.glob("*.zstd")
                  if p.name.endswith(tuple(s + ".zstd" for s in STORAGE_SUFFIXES)))
    if not zstd:
        return None
    shown = ", ".join(zstd[:3]) + (", ..." if len(zstd) > 3 else "")
    return (f"{path} has no metadata.yaml and {len(zstd)} zstd-compressed split(s) ({shown}) "
            f"that only a metadata.yaml can describe: decompress them (zstd -d --rm "
            f"{path}/*.zstd), then run cdpr-bag reindex {path}")


def _check_version(path: Path) -> None:
    """Refuse a metadata.yaml whose ``version`` is not one this reader takes (4 to 9)."""
    if "version" not in (meta := read_metadata(path)):
        return  # unreadable or without one: rosbags says what is wrong
    version = meta["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise BagError(f"{path / 'metadata.yaml'}: version must be an integer (rosbag2 writes "
                       f"{MIN_VERSION} to {MAX_VERSION}), got {version!r}")
    if not MIN_VERSION <= version <= MAX_VERSION:
        raise BagError(f"{path / 'metadata.yaml'}: metadata version {version} is not supported: "
                       f"this reader takes versions {MIN_VERSION} to {MAX_VERSION} (ROS 2 Foxy "
                       f"to Jazzy)")


def _has_wal(path: Path) -> bool:
    dbs = [path] if path.is_file() else list(path.glob("*.db3"))
    return any((wal := db.with_name(db.name + "-wal")).exists() and wal.stat().st_size > 0
               for db in dbs)
