"""What `cdpr-bag info` prints: a bag's topics, types, counts, time span, storage, definitions."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import MessageDefinitionFormat

from cdpr_ros.bags.metadata import ACTIVE_DIR, STORAGE_SUFFIXES, read_metadata, split_files
from cdpr_ros.bags.qos import describe_qos
from cdpr_ros.bags.reader import BagReader
from cdpr_ros.bags.writer import DROPPED_KEY, LOST_KEY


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
    lost: dict[str, int] = field(default_factory=dict)  # the recorder's lost-message counts
    dropped: dict[str, int] = field(default_factory=dict)  # dropped by the recorder (its cache)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else \
            (self.end_ns - self.start_ns) / 1e9


def summarize(path: str | Path) -> BagSummary:
    """What `cdpr-bag info` prints: topics, types, counts, time span, storage, definitions."""
    path = Path(path)
    with BagReader(path) as bag:
        files = [Path(str(s.path)).name for s in bag.storages()]
        meta = read_metadata(path) if path.is_dir() else {}
        storage = meta.get("storage_identifier") or (
            "mcap" if files and files[0].endswith(".mcap") else "sqlite3")
        chunk = _mcap_chunk_compression(bag) if storage == "mcap" else ""
        compression = ", ".join(
            bag.compression + ([f"{chunk} (mcap chunks)"] if chunk else [])) or "none"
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
                            if p.suffix in STORAGE_SUFFIXES) if active and active.is_dir() else []
        return BagSummary(
            path=str(path), storage=storage, files=files, version=meta.get("version"),
            ros_distro=bag.ros_distro, compression=compression,
            message_count=sum(t.count for t in topics.values()),
            start_ns=bounds[0] if bounds else None, end_ns=bounds[1] if bounds else None,
            topics=sorted(topics.values(), key=lambda t: t.name), incomplete=incomplete,
            unlisted=sorted(p.name for p in split_files(path) if p.name not in files)
            if path.is_dir() and meta else [],
            lost=_counts(meta, LOST_KEY), dropped=_counts(meta, DROPPED_KEY),
        )


def _counts(meta: dict, key: str) -> dict[str, int]:
    """The recorder's per-topic counts under ``key`` of metadata.yaml's custom_data (lost,
    dropped; {} if none or unreadable: another recorder's key of the same name says nothing)."""
    text = (meta.get("custom_data") or {}).get(key)
    try:
        counts = json.loads(text) if text else {}
        return {str(k): int(v) for k, v in counts.items()}
    except (TypeError, ValueError, AttributeError):
        return {}


def _mcap_chunk_compression(bag: BagReader) -> str:
    names = {getattr(c, "compression", "") for s in bag.storages()
             for c in getattr(s, "chunks", [])}
    return ",".join(sorted(n for n in names if n))


def format_summary(summary: BagSummary) -> str:
    """The summary as `cdpr-bag info` prints it (like `ros2 bag info`, plus definitions)."""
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
    if any(summary.lost.values()):
        lines.append("Lost while recording (gaps in the publishers' sequence numbers): "
                     + ", ".join(f"{topic} {count}" for topic, count in summary.lost.items()
                                 if count))
    if any(summary.dropped.values()):
        lines.append("Dropped by the recorder (its write cache was full, max_cache_size): "
                     + ", ".join(f"{topic} {count}" for topic, count in summary.dropped.items()
                                 if count))
    missing = [t.name for t in summary.topics if t.definition == "none"]
    if missing:
        lines.append(f"No message definition stored for: {', '.join(missing)}")
    if summary.unlisted:
        lines.append("Complete split(s) missing from metadata.yaml (run `cdpr-bag reindex`): "
                     + ", ".join(summary.unlisted))
    if summary.incomplete:
        lines.append("Incomplete split(s), not part of the bag: " + ", ".join(summary.incomplete))
    return "\n".join(lines)
