"""Rebuilding metadata.yaml from a bag folder's split files (`ros2 bag reindex`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2.metadata import dump_qos_v9

from cdpr_ros.bags.definitions import definition_hash
from cdpr_ros.bags.errors import BagError
from cdpr_ros.bags.metadata import (
    EMPTY_START,
    check_version,
    read_metadata,
    split_files,
    time_span,
    write_metadata,
)
from cdpr_ros.bags.reader import BagReader, compressed_files_hint


def reindex(path: str | Path) -> dict[str, Any]:
    """Rewrite ``<path>/metadata.yaml`` from the complete storage files in the folder.

    The recovery for a recorder killed while it closed a split (the split file is complete but
    not yet listed) or a lost metadata.yaml. Files that cannot be read (a truncated split) are
    an error; the open split of a killed recorder is under .active/ and is not looked at.
    Messages stored as zstd frames (per-message compression) are recorded as
    ``compression_format: zstd``, ``compression_mode: message``, others as uncompressed;
    whole-file compressed splits (``.db3.zstd``) are refused with what to do, and so is a
    metadata.yaml of a version the reader refuses (nothing is rewritten then).
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"not a bag folder: {path}")
    try:  # what info and the player refuse is not rewritten either
        check_version(path)
    except BagError as exc:
        raise BagError(f"{exc}; nothing rewritten (delete it to rebuild it from the files)") \
            from None
    files = split_files(path)
    if not files:
        raise BagError(compressed_files_hint(path) or f"no .mcap or .db3 files in {path}")
    kinds = {p.suffix for p in files}
    if len(kinds) > 1:
        raise BagError(f"{path} mixes .mcap and .db3 files")
    old = read_metadata(path) if (path / "metadata.yaml").exists() else {}
    topics: dict[tuple[str, str], dict[str, Any]] = {}
    entries: list[dict[str, Any]] = []
    framed = {True: 0, False: 0}  # messages stored as zstd frames, and not
    for file in files:
        counts: dict[int, int] = {}
        with BagReader(file) as bag:
            for conn, _, _ in bag.messages():
                counts[conn.id] = counts.get(conn.id, 0) + 1
            framed[True] += bag.decompressed
            framed[False] += sum(counts.values()) - bag.decompressed
            for conn in bag.connections:
                key = (conn.topic, conn.msgtype)
                if key not in topics:
                    qos = list(getattr(conn.ext, "offered_qos_profiles", []))
                    digest = conn.digest or (
                        definition_hash(conn.msgtype, conn.msgdef.data)
                        if conn.msgdef.format == MessageDefinitionFormat.MSG else "")
                    topics[key] = {"topic_metadata": {
                        "name": conn.topic, "type": conn.msgtype, "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(qos),
                        "type_description_hash": digest},
                        "message_count": 0}
                topics[key]["message_count"] += counts.get(conn.id, 0)
            bounds = bag.bounds()
        start, end = bounds if bounds else (EMPTY_START, EMPTY_START)
        entries.append({"path": file.name, "starting_time": {"nanoseconds_since_epoch": start},
                        "duration": {"nanoseconds": end - start},
                        "message_count": sum(counts.values())})
    if framed[True] and framed[False]:
        raise BagError(f"{path}: {framed[True]} of {framed[True] + framed[False]} messages are "
                       f"zstd frames and the rest are not; a bag compresses all or none")
    # a message stored as a zstd frame: the recorder compressed it (--compression-mode
    # message); the files are plain .mcap/.db3, whatever the old metadata.yaml said
    compression = ("zstd", "message") if framed[True] else ("", "")
    start, duration = time_span(entries)
    info = {
        "version": 9, "storage_identifier": "mcap" if ".mcap" in kinds else "sqlite3",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(e["message_count"] for e in entries),
        "topics_with_message_count": list(topics.values()),
        "compression_format": compression[0],
        "compression_mode": compression[1],
        "relative_file_paths": [e["path"] for e in entries], "files": entries,
        "custom_data": old.get("custom_data"), "ros_distro": old.get("ros_distro") or "rosbags",
    }
    write_metadata(path, info)
    return info
