"""A bag folder on disk: its split files, where the open split lives, and metadata.yaml
(read leniently, written atomically) with the time span it states."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from cdpr_ros.bags.errors import BagError

STORAGE_SUFFIXES = (".mcap", ".db3")
MIN_VERSION, MAX_VERSION = 4, 9  # the metadata.yaml versions a bag folder may have
ACTIVE_DIR = ".active"  # the split being written lives here until it is closed
EMPTY_START = 2**63 - 1  # rosbag2's starting_time of a bag without messages


def split_files(path: Path) -> list[Path]:
    """The storage files directly in a bag folder, in split order (``<name>_<k>``)."""
    def key(p: Path) -> tuple[int, str]:
        match = re.search(r"_(\d+)$", p.stem)
        return (int(match.group(1)) if match else -1, p.name)

    return sorted((p for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES and p.is_file()),
                  key=key)


def read_metadata(path: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of ``<path>/metadata.yaml``; {} if unreadable."""
    try:
        data = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        return dict(data["rosbag2_bagfile_information"])
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}


def check_version(path: Path) -> None:
    """Refuse a ``<path>/metadata.yaml`` whose ``version`` is not one that is read here (4 to
    9); one without a version, or unreadable, passes (the reader says what is wrong)."""
    if "version" not in (meta := read_metadata(path)):
        return
    version = meta["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise BagError(f"{path / 'metadata.yaml'}: version must be an integer (rosbag2 writes "
                       f"{MIN_VERSION} to {MAX_VERSION}), got {version!r}")
    if not MIN_VERSION <= version <= MAX_VERSION:
        raise BagError(f"{path / 'metadata.yaml'}: metadata version {version} is not supported: "
                       f"this reader takes versions {MIN_VERSION} to {MAX_VERSION} (ROS 2 Foxy "
                       f"to Jazzy)")


def write_metadata(path: Path, info: dict[str, Any]) -> None:
    """Write ``<path>/metadata.yaml`` atomically (a temp file, fsync, rename)."""
    target = path / "metadata.yaml"
    tmp = target.with_name(target.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False,
                                default_flow_style=False))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, target)


def time_span(files: Iterable[dict[str, Any]]) -> tuple[int, int]:
    """(starting_time, duration) in ns over metadata ``files`` entries that hold messages;
    (EMPTY_START, 0) if none does."""
    spans = [(f["starting_time"]["nanoseconds_since_epoch"], f["duration"]["nanoseconds"])
             for f in files if f["message_count"]]
    start = min((s for s, _ in spans), default=EMPTY_START)
    end = max((s + d for s, d in spans), default=start)
    return start, end - start
