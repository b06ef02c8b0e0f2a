"""rosbag2 bags through `rosbags`, no rclpy needed: open and inspect, read, write rolling splits,
reindex, and the pure side of playback.

Bags written here are rosbag2 format version 9 (MCAP or sqlite3) with every type's full
message definition and the publishers' QoS, so `ros2 bag`, the mcap tools, Foxglove and
PlotJuggler open them, and a reader without our packages can decode them.

Modules (laid out like ``rosbags.rosbag2``): ``errors``, ``definitions`` (message definitions,
interface files, generated classes), ``qos``, ``metadata`` (the folder's split files and
metadata.yaml), ``reader``, ``writer``, ``info``, ``reindex``, ``topics`` (name helpers, topic
selection, remaps), ``playback`` (clock, window, topic plan), ``scheduler`` (the
player's timing loop).
"""

from cdpr_ros.bags.definitions import (
    MessageDefinitions,
    find_interface_file,
    import_message_class,
    interface_prefixes,
    split_type,
)
from cdpr_ros.bags.errors import BagError
from cdpr_ros.bags.info import BagSummary, TopicSummary, format_summary, summarize
from cdpr_ros.bags.metadata import ACTIVE_DIR, EMPTY_START, split_files
from cdpr_ros.bags.playback import (
    PlaybackClock,
    PlaybackPlan,
    Prefetch,
    merge_by_time,
    plan_playback,
    playback_window,
)
from cdpr_ros.bags.qos import describe_qos, qos_from_profile
from cdpr_ros.bags.reader import BagReader
from cdpr_ros.bags.reindex import reindex
from cdpr_ros.bags.snapshot import SnapshotBuffer
from cdpr_ros.bags.topics import (
    TopicSelection,
    absolute_topic,
    compile_regex,
    is_hidden_topic,
    parse_remap,
    regex_error,
)
from cdpr_ros.bags.writer import COMPRESSIONS, STORAGES, BagWriter, TopicSpec

__all__ = [
    "ACTIVE_DIR",
    "COMPRESSIONS",
    "EMPTY_START",
    "STORAGES",
    "BagError",
    "BagReader",
    "BagSummary",
    "BagWriter",
    "MessageDefinitions",
    "PlaybackClock",
    "PlaybackPlan",
    "Prefetch",
    "SnapshotBuffer",
    "TopicSelection",
    "TopicSpec",
    "TopicSummary",
    "absolute_topic",
    "compile_regex",
    "describe_qos",
    "find_interface_file",
    "format_summary",
    "import_message_class",
    "interface_prefixes",
    "is_hidden_topic",
    "parse_remap",
    "regex_error",
    "merge_by_time",
    "plan_playback",
    "playback_window",
    "qos_from_profile",
    "reindex",
    "split_files",
    "split_type",
    "summarize",
]
