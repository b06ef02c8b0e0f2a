"""Reading rosbag2 bags: folders (metadata versions 4 to 9, MCAP or sqlite3, split or not) and
single .mcap / .db3 files (zstd-compressed too), without writing anything beside them."""

from __future__ import annotations

import shutil
import sqlite3
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import closing
from pathlib import Path, PurePath
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader

from cdpr_ros.bags.errors import BagError, oneline
from cdpr_ros.bags.metadata import STORAGE_SUFFIXES, check_version, read_metadata

if sys.version_info >= (3, 14):
    from compression import zstd
else:  # the zstd module rosbags itself uses
    from backports import zstd

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"  # the first four bytes of every zstd frame
ZSTD_SUFFIXES = tuple(s + ".zstd" for s in STORAGE_SUFFIXES)  # --compression-mode file


class BagReader:
    """An open rosbag2 bag: a folder (metadata versions 4 to 9, MCAP or sqlite3, split or not),
    or a single .mcap / .db3 file without metadata.yaml. Every failure is a one-line BagError.

    Compression is found in the data, not only taken from metadata.yaml: messages stored as
    zstd frames (``--compression-mode message``) are decompressed whatever metadata.yaml says
    or without one, and a single ``.db3.zstd`` / ``.mcap.zstd`` file (``--compression-mode
    file``) is decompressed into a temp dir; ``compression`` says what was found.

    Nothing is written beside the bag: rosbags opens sqlite3 files with ``immutable=1``, so a
    WAL-mode .db3 gets no -wal/-shm files. A bag that has a non-empty -wal file beside it (a
    crashed WAL-mode recording) is copied to a temp dir and checkpointed there first, since
    ``immutable`` would ignore the frames in the WAL.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.compression: list[str] = []  # what was found, e.g. 'zstd (message)'; [] none
        self.decompressed = 0  # messages read so far that were stored as zstd frames
        try:
            source = self._resolve(self.path)
            if _has_wal(source):
                source = self._checkpointed_copy(source)
            self.reader = Reader(source)
            self.reader.open()
            self._find_compression()
        except Exception as exc:
            if hasattr(self, "reader"):
                self.close()
            self._cleanup()
            if isinstance(exc, BagError):
                raise
            raise BagError(f"cannot read bag {self.path}: {oneline(exc)}") from None

    def _resolve(self, path: Path) -> Path:
        if not path.exists():
            raise BagError(f"no such bag: {path}")
        if path.is_dir() and (path / "metadata.yaml").is_file():
            check_version(path)
            _check_file_compression(path)
        if path.is_dir() and not (path / "metadata.yaml").exists():
            files = sorted(p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES)
            packed = sorted(p for p in path.iterdir() if p.name.endswith(ZSTD_SUFFIXES))
            if len(files) == 1:
                return files[0]
            if not files and len(packed) == 1:
                return self._unpacked(packed[0])
            if not files and (hint := compressed_files_hint(path)):
                raise BagError(hint)
            raise BagError(f"{path} has no metadata.yaml and {len(files)} storage files; "
                           "give one .mcap/.db3 file instead")
        if path.is_file() and path.name.endswith(ZSTD_SUFFIXES):
            return self._unpacked(path)
        if path.is_file() and path.suffix not in STORAGE_SUFFIXES:
            raise BagError(f"not a bag: {path} (expected a bag folder, a .mcap or a .db3 file, "
                           "or one compressed as .mcap.zstd / .db3.zstd)")
        return path

    def _unpacked(self, packed: Path) -> Path:
        """``packed`` (a whole-file zstd split) decompressed into a temp dir."""
        self._tmp = tempfile.TemporaryDirectory(prefix="cdpr-bag-")
        dest = Path(self._tmp.name) / packed.name.removesuffix(".zstd")
        try:
            with zstd.open(packed, "rb") as src, dest.open("wb") as out:
                shutil.copyfileobj(src, out)
        except (OSError, zstd.ZstdError, EOFError) as exc:
            raise BagError(f"cannot decompress {packed}: {oneline(exc)}") from None
        self.compression.append("zstd (file)")
        return dest

    def _find_compression(self) -> None:
        """What the first message of each file says: zstd frames or not (CDR starts with its
        encapsulation header, 0x00 first). Frames where metadata.yaml states none are
        decompressed by :meth:`messages`; plain messages where it states them are refused."""
        stated = self.reader.compression_mode
        if stated == "file":
            self.compression.append(f"{self.reader.compression_format} (file)")
        framed = {Path(str(s.path)).name: first[:4] == ZSTD_MAGIC for s in self.storages()
                  if (first := _first_message(s)) is not None}
        if stated == "message":
            if plain := [name for name, frame in framed.items() if not frame]:
                raise BagError(f"{self.path / 'metadata.yaml'} says compression_mode: message, "
                               f"but the messages of {plain[0]} are not zstd frames; run "
                               f"cdpr-bag reindex {self.path} to rewrite it from the files")
            self.compression.append(f"{self.reader.compression_format} (message)")
        elif any(framed.values()):
            said = (f"; metadata.yaml says {stated or 'none'}"
                    if (self.path / "metadata.yaml").is_file() else "")
            self.compression.append(f"zstd (message, found in the data{said})")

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
        """Messages in storage order (file by file, by time stamp in each), as `ros2 bag play`,
        decompressed."""
        try:
            for conn, stamp, data in self.reader.messages(connections, start, stop):
                if data[:4] == ZSTD_MAGIC:  # stored compressed, metadata.yaml not saying so
                    data = zstd.decompress(data)
                    self.decompressed += 1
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


def _check_file_compression(path: Path) -> None:
    """Refuse a folder whose metadata.yaml lists zstd-compressed files without saying
    ``compression_mode: file``, or says so of files that are not."""
    meta = read_metadata(path)
    whole = str(meta.get("compression_mode") or "").lower() == "file"
    for name in meta.get("relative_file_paths") or []:
        file = path / PurePath(str(name)).name
        try:
            with file.open("rb") as fh:
                packed = fh.read(4) == ZSTD_MAGIC
        except OSError:
            continue  # missing: rosbags names it
        if packed != whole:
            said = f"compression_mode: {meta.get('compression_mode') or 'none'}"
            raise BagError(
                f"{path / 'metadata.yaml'} says {said}, but {file.name} is "
                + ("a zstd-compressed file: decompress it (zstd -d --rm) and run cdpr-bag "
                   f"reindex {path}" if packed else "not zstd-compressed: run cdpr-bag "
                   f"reindex {path} to rewrite metadata.yaml from the files"))


def _first_message(storage: Any) -> bytes | None:
    """The bytes of a storage file's first message (sqlite3: the first row stored), or None if
    it has none or it cannot be read here (reading the messages then says what is wrong)."""
    try:
        if (db := getattr(storage, "dbconn", None)) is not None:  # no scan of the table
            row = db.execute("SELECT data FROM messages LIMIT 1").fetchone()
            return None if row is None else bytes(row[0])
        meta = storage.metadata
        if not meta.message_count:
            return None
        stream = storage.messages(storage.connections, meta.start_time, meta.start_time + 1)
        try:
            first = next(stream, None)
        finally:
            stream.close()
        return None if first is None else bytes(first[2])
    except Exception:  # a damaged file: BagReader.messages reports it where it reads
        return None


def _has_wal(path: Path) -> bool:
    dbs = [path] if path.is_file() else list(path.glob("*.db3"))
    return any((wal := db.with_name(db.name + "-wal")).exists() and wal.stat().st_size > 0
               for db in dbs)
