"""bag_recorder: record topics into a rosbag2 bag (MCAP or sqlite3) with rolling splits.

Messages are stored as received on the wire (raw subscriptions), stamped with the node clock
(so use_sim_time works; what comes before the first /clock is stamped with its time), with each
type's full definition and the publishers' QoS. Splits close every `max_bag_duration` s /
`max_bag_size` bytes: each closed split is a complete file listed in <output>/metadata.yaml.
The open split is put on disk every `flush_period` s (an MCAP chunk written, the sqlite3 WAL
committed, fsynced), so a kill -9 or a power cut loses at most about that much: `cdpr-bag
recover <output>` salvages the split it left under .active/. `snapshot_mode` keeps the last
`max_cache_duration` in memory and writes it on `~/snapshot`. Messages lost on the way (gaps in
each publisher's sequence numbers, cdpr_ros.bags.lost) are counted per topic (metadata.yaml's
custom_data, `cdpr-bag info`, /diagnostics `cdpr/bag_recorder`).

The callbacks never wait on the disk: they only push (topic, stamp, bytes) into a bounded
double-buffered cache (cdpr_ros.bags.cache, as rosbag2's), and a writer thread swaps its buffers
and writes each full one as a batch, then checks the time split and the flush. A message that
finds its buffer full (`max_cache_size`) is dropped and counted per topic as dropped by the
recorder, beside the lost count. A clean stop (SIGINT, SIGTERM) drains the cache before the bag
is closed: nothing pushed is lost.

Thread safety: the BagWriter belongs to the writer thread: it is made (the node's start waits
for it, and raises its error), written, split, flushed and closed there and nowhere else. Not a
lock shared with the executor, because a sqlite3 split's connection refuses any thread but the
one that opened it, and one owner needs no lock. The `~/split_bagfile` and `~/snapshot`
services hand the thread a request and wait for its answer (the file closed); before a request
the thread writes what the cache holds, so a requested split closes with every message received
before it. Parameter changes only set the writer's max_duration_ns / max_size (an int each);
the executor only reads its counters; the lost and dropped counts reach it as copies made on
the writer thread.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from functools import partial
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.subscription import Subscription
from std_srvs.srv import Trigger

from cdpr_ros.bags import (
    COMPRESSIONS,
    STORAGES,
    BagError,
    BagWriter,
    MessageDefinitions,
    SnapshotBuffer,
    TopicSelection,
    TopicSpec,
    qos_from_profile,
    regex_error,
)
from cdpr_ros.bags.cache import MessageCache
from cdpr_ros.bags.lost import SequenceGaps
from cdpr_ros.bags.writer import FLUSH_PERIOD
from cdpr_ros.ros.contract import adapted_qos
from cdpr_ros.ros.message_info import with_message_info
from cdpr_ros.ros.params import Param, ParameterTable, topic_names_error
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING

SUBSCRIPTION_DEPTH = 1000  # keep-last depth of the recording subscriptions
SPLIT_CHECK_PERIOD = 0.1  # s: how often an idle split is checked (max_bag_duration, flush)
BATCH_PERIOD = 0.02  # s: the writer thread writes at most this often while messages come
MAX_CACHE_SIZE = 100 * 1024 * 1024  # bytes: the default bound of each buffer of the cache
REQUEST_TIMEOUT = 60.0  # s: the longest a service waits for the writer thread's answer

PARAMETERS = ParameterTable(
    Param("output", "", "bag folder to create (refused if it exists); default "
          "rosbag2_<date-time>", read_only=True),
    Param("topics", [], "topics to record (relative names are taken from '/')",
          array="string_array", read_only=True),
    Param("regex", "", "also record topics whose full name matches this regex (re.fullmatch)",
          read_only=True),
    Param("all", False, "record every topic, discovering new ones as they appear (hidden ones "
          "excluded)", read_only=True),
    Param("services", [], "record the introspection events of these services "
          "(<service>/_service_event; the service must have introspection on)",
          array="string_array", read_only=True),
    Param("all_services", False, "record the events of every service that publishes them",
          read_only=True),
    Param("storage", "mcap", "storage plugin", choices=STORAGES, read_only=True),
    Param("compression", "none", "zstd: compressed MCAP chunks / per-message zstd for sqlite3",
          choices=COMPRESSIONS, read_only=True),
    Param("paused", False, "drop incoming messages while true (start paused, or pause/resume "
          "at run time)"),
    Param("max_bag_duration", 10.0, "close the split when its first message is this old (0: no "
          "time splits)", unit="s", low=0.0, high=86400.0),
    Param("max_bag_size", 0, "message data per split (0: no size splits)", unit="bytes",
          low=0, high=2**62),
    Param("flush_period", FLUSH_PERIOD, "put the open split on disk (MCAP chunk written, sqlite3 "
          "committed, fsync) when a message has waited this long: a kill -9 or power cut loses "
          "at most this much (+0.1 s) of it, salvaged by cdpr-bag recover", unit="s", low=0.01,
          high=60.0, read_only=True),
    Param("exclude", "", "do not record topics whose full name matches this regex "
          "(re.fullmatch; wins over topics, regex and all)", read_only=True),
    Param("repeat_transient_local", False, "write the last message of each transient-local "
          "topic again at the start of every split, stamped at the split edge (as ros2 bag "
          "record --repeat-transient-local): each split plays on its own", read_only=True),
    Param("discovery_period", 0.1, "time between polls of the ROS graph for new topics and "
          "publishers", unit="s", low=0.01, high=60.0, read_only=True),
    Param("snapshot_mode", False, "keep messages in memory (the last max_cache_duration) and "
          "write them only on ~/snapshot, each snapshot a split file of its own (as ros2 bag "
          "record --snapshot-mode)", read_only=True),
    Param("max_cache_duration", 10.0, "snapshot mode: the time of messages kept", unit="s",
          low=0.01, high=86400.0, read_only=True),
    Param("max_cache_size", MAX_CACHE_SIZE, "message data each buffer of the write cache "
          "holds while the disk lags (a message beyond it is dropped and counted; at worst "
          "twice this in memory); snapshot mode: at most this much message data kept (0: no "
          "limit)", unit="bytes", low=0, high=2**62, read_only=True),
) + SCHEDULING
DIAGNOSTIC_NAME = "cdpr/bag_recorder"


def validate(changes: dict[str, Any], values: dict[str, Any]) -> str | None:
    """What the table cannot check: the regex compiles, topic names are valid, and there is
    something to record (reason named by parameter, or None)."""
    if reason := regex_error(changes, ("regex", "exclude")):
        return reason
    if "topics" in changes and (reason := topic_names_error(changes["topics"])):
        return f"topics: {reason}"
    if "services" in changes and (reason := topic_names_error(changes["services"])):
        return f"services: {reason}"
    chosen = ("topics", "regex", "all", "services", "all_services")
    merged = {**values, **changes}
    if set(chosen) & changes.keys() and not any(merged.get(k) for k in chosen):
        return "nothing to record: set topics, regex, all:=true, services or all_services:=true"
    return None


@dataclass
class WriterRequest:
    """Work for the writer thread (a service's): ``run(writer)`` gives the answer's text."""

    run: Callable[[BagWriter], str]
    done: threading.Event = field(default_factory=threading.Event)
    answer: str = ""
    error: str | None = None


class BagRecorder(Node):
    """Records `topics`, topics matching `regex`, or `all` topics (discovered as they appear)."""

    def __init__(self) -> None:
        super().__init__("bag_recorder")
        self._writer: BagWriter | None = None
        values = PARAMETERS.declare(self, validate=validate)
        PARAMETERS.bind(self, validate=validate, apply=self._apply)
        self._selection = TopicSelection.of(values["topics"], values["regex"], values["all"],
                                            values["exclude"], values["services"],
                                            values["all_services"])
        self._repeat = bool(values["repeat_transient_local"])
        self._paused = bool(values["paused"])
        output = values["output"] or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self._defs = MessageDefinitions()
        self._snapshot = SnapshotBuffer(int(values["max_cache_duration"] * 1e9),
                                        values["max_cache_size"]) \
            if values["snapshot_mode"] else None
        # use_sim_time: what arrives before the first /clock has no time to be stamped with;
        # it waits here and is stamped with the first clock time (not 0)
        self._before_clock: list[tuple[str, bytes]] = []
        self._subs: dict[str, Subscription] = {}
        self._gaps = SequenceGaps()
        self._cache = MessageCache(0 if self._snapshot else values["max_cache_size"])
        self._write_error: BaseException | None = None
        self._new_topics: deque[tuple[TopicSpec, bool]] = deque()  # added by the writer thread
        self._requests: deque[WriterRequest] = deque()
        self._dropping: set[str] = set()  # topics whose first drop was logged
        self._finished = False  # the writer thread closed the bag
        writer = self._start_writer(partial(
            BagWriter, output, storage=values["storage"], compression=values["compression"],
            # a snapshot is one split: no time or size splits then
            max_duration_ns=0 if self._snapshot else int(values["max_bag_duration"] * 1e9),
            max_size=0 if self._snapshot else values["max_bag_size"],
            flush_period=values["flush_period"],
            custom_data={"recorder": "cdpr_ros bag_recorder"}))
        self._skipped: set[str] = set()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(values["discovery_period"], self._discover, clock=steady)
        self.create_timer(SPLIT_CHECK_PERIOD, self._check_split, clock=steady)
        self.create_service(Trigger, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(Trigger, "~/split_bagfile", self._srv_split)
        self.create_service(Trigger, "~/snapshot", self._srv_snapshot)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"recording {self._selection.describe()} into {writer.path} "
            f"({writer.storage}, compression {writer.compression})"
            f"{' [paused]' if self._paused else ''}"
            + (f" [snapshot mode: the last {values['max_cache_duration']} s in memory, written "
               "on ~/snapshot]" if self._snapshot else ""))
        self._discover()

    def _apply(self, changes: dict[str, Any]) -> None:
        """Run-time changes, once rclpy has committed them."""
        writer = self._writer
        for name, value in changes.items():
            if name == "paused":
                self._paused = bool(value)
            elif writer is not None and name == "max_bag_duration":
                writer.max_duration_ns = int(value * 1e9)
            elif writer is not None and name == "max_bag_size":
                writer.max_size = int(value)

    # -- discovery and recording --------------------------------------------------------------

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or not self._selection.wants(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"it has {len(types)} types ({', '.join(types)})")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: wait for a publisher and its QoS
            self._subscribe(topic, types[0], [p.qos_profile for p in publishers])

    def _subscribe(self, topic: str, msgtype: str, offered: list[Any]) -> None:
        try:
            msg_class, msgdef, rihs01 = self._defs.installed(msgtype)
        except BagError as exc:
            self._skip(topic, str(exc))
            return
        qos = [qos_from_profile(p) for p in offered]
        assert self._writer is not None
        recording = adapted_qos(offered, SUBSCRIPTION_DEPTH)
        repeat = self._repeat and recording.durability == DurabilityPolicy.TRANSIENT_LOCAL
        # added to the bag by the writer thread, before any message of the topic is written
        self._new_topics.append((TopicSpec(topic, msgtype, msgdef, rihs01, tuple(qos)), repeat))
        # no message-lost event (cdpr_ros.bags.lost: it deadlocks the Jazzy rmw_fastrtps under
        # a flood); the sequence numbers in the message info count the losses instead
        self._subs[topic] = self.create_subscription(
            msg_class, topic,
            with_message_info(partial(self._on_message, topic)),
            recording, raw=True)
        self._gaps.publishers(topic, self._subs[topic].get_publisher_count())
        self.get_logger().info(f"subscribed to {topic} [{msgtype}]"
                               f"{' (repeated in every split)' if repeat else ''}")

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        if self._writer is None:
            return
        if gap := self._gaps.observe(topic, int(info["publication_sequence_number"] or 0),
                                     self._subs[topic].get_publisher_count):
            self._on_lost(topic, gap)
        if self._paused:
            return
        now = self.get_clock().now().nanoseconds
        if now == 0 and self.get_parameter("use_sim_time").value:
            self._before_clock.append((topic, data))
            return
        if self._before_clock:
            self._flush_before_clock(now)
        self._store(topic, now, data)

    def _store(self, topic: str, stamp: int, data: bytes) -> None:
        assert self._writer is not None
        if self._snapshot is not None:
            self._snapshot.append(topic, stamp, data)
            return
        if not self._cache.push(topic, stamp, data) and not self._cache.closed \
                and topic not in self._dropping:
            self._dropping.add(topic)
            self.get_logger().warning(
                f"dropping messages of {topic}: the write cache is full (max_cache_size "
                f"{self._cache.max_bytes} bytes, the disk lags); /diagnostics has the count")

    def _flush_before_clock(self, now: int) -> None:
        waiting, self._before_clock = self._before_clock, []
        self.get_logger().info(f"{len(waiting)} message(s) came before the first /clock: "
                               f"stamped with its time, {now} ns")
        for topic, data in waiting:
            self._store(topic, now, data)

    def _on_lost(self, topic: str, gap: int) -> None:
        """A gap in the sequence numbers (the running total is in self._gaps.lost)."""
        if self._gaps.lost[topic] == gap:  # the first one
            self.get_logger().warning(
                f"messages lost on {topic} (gaps in the publisher's sequence numbers, "
                f"{self._gaps.lost[topic]} so far); /diagnostics has the count")

    def _check_split(self) -> None:
        """The executor's share of the housekeeping (the writer thread checks the splits)."""
        if self._write_error is not None and not self._thread.is_alive():
            raise self._write_error  # here, as a write error in a callback was
        if self._writer is None:
            return
        for topic, sub in self._subs.items():  # a topic is counted while it has one publisher
            self._gaps.publishers(topic, sub.get_publisher_count())
        now = self.get_clock().now().nanoseconds
        if self._before_clock and now != 0:
            self._flush_before_clock(now)

    # -- the writer thread --------------------------------------------------------------------

    def _start_writer(self, make: Callable[[], BagWriter]) -> BagWriter:
        """Start the writer thread; it makes the writer with ``make`` (its error is raised)."""
        made = threading.Event()
        self._thread = threading.Thread(target=self._write_loop, args=(make, made),
                                        name="bag_writer", daemon=True)
        self._thread.start()
        made.wait()
        if self._writer is None:  # the folder exists, cannot be made, ...
            raise self._write_error or BagError("the bag writer did not start")
        return self._writer

    def _write_loop(self, make: Callable[[], BagWriter], made: threading.Event) -> None:
        """Make the BagWriter, then write the cache's batches and answer the requests until the
        cache is closed and empty; then close the bag. The writer is used nowhere else."""
        try:
            self._writer = writer = make()
        except BaseException as exc:
            self._write_error = exc
            return
        finally:
            made.set()
        try:
            while True:
                if self._cache.wait(SPLIT_CHECK_PERIOD) and not (
                        self._requests or self._cache.closed):
                    # let a batch gather: one wake-up per BATCH_PERIOD, not one per message,
                    # so the callbacks keep the GIL (measured: woken per message, the
                    # recorder alone lost 19 214 of 50 000 at 10 k msg/s; 0 before the thread)
                    time.sleep(BATCH_PERIOD)
                self._write_batch(writer, self._cache.swap())
                while self._requests:
                    self._answer(writer, self._requests.popleft())
                if self._cache.finished:
                    break
                if writer.split_due(self.get_clock().now().nanoseconds):
                    self._closed_split(writer.split())
                writer.flush_if_due()
            self._write_batch(writer, [])  # the final counts, and topics never written
            writer.close()
            self._finished = True
        except BaseException as exc:  # told by _check_split (the executor) and close()
            self._write_error = exc
            self._cache.close()
        finally:
            while self._requests:
                self._answer(writer, self._requests.popleft(), refuse=True)

    def _write_batch(self, writer: BagWriter, batch: list[tuple[str, int, bytes]]) -> None:
        """Write ``batch`` after the topics subscribed to since the last one; the counts go
        with it into the writer (writer thread)."""
        while self._new_topics:
            writer.add_topic(*self._new_topics.popleft())
        writer.lost = dict(self._gaps.lost)
        writer.dropped = self._cache.dropped()
        for topic, stamp, data in batch:
            closed = writer.write(topic, stamp, data)
            if closed is not None:
                self._closed_split(closed)

    def _answer(self, writer: BagWriter, request: WriterRequest, refuse: bool = False) -> None:
        """Run a service's request, after what the cache holds (writer thread)."""
        try:
            if refuse:
                request.error = "the bag writer has stopped"
            else:
                self._write_batch(writer, self._cache.swap())
                request.answer = request.run(writer)
        except BagError as exc:
            request.error = str(exc)
        finally:
            request.done.set()

    def _ask(self, run: Callable[[BagWriter], str]) -> tuple[bool, str]:
        """Have the writer thread ``run`` (a service's work) and wait for it: (ok, text)."""
        request = WriterRequest(run)
        self._requests.append(request)
        self._cache.kick()
        deadline = time.monotonic() + REQUEST_TIMEOUT
        while not request.done.wait(0.05):
            if not self._thread.is_alive() and not request.done.is_set():
                return False, "the bag writer has stopped"
            if time.monotonic() > deadline:
                return False, f"the bag writer did not answer within {REQUEST_TIMEOUT} s"
        return (False, request.error) if request.error is not None else (True, request.answer)

    def _closed_split(self, closed: Any, why: str = "") -> None:
        self.get_logger().info(f"closed split {closed.name}{why}")

    def _publish_diagnostics(self) -> None:
        writer = self._writer
        if writer is None:
            return
        lost_counts, dropped_counts = dict(self._gaps.lost), self._cache.dropped()
        lost, dropped = sum(lost_counts.values()), sum(dropped_counts.values())
        problems = [f"{lost} message(s) lost"] * bool(lost) \
            + [f"{dropped} message(s) dropped by the recorder"] * bool(dropped)
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if problems else DiagnosticStatus.OK,
            name=DIAGNOSTIC_NAME, hardware_id=self.get_name(),
            message=", ".join(problems) or "recording")
        values = {"messages": str(writer.message_count), "split": str(writer.split_index),
                  "topics": str(len(self._subs)), "paused": str(self._paused).lower(),
                  "lost": str(lost), "dropped": str(dropped),
                  "cache_messages": str(len(self._cache)), "cache_bytes": str(self._cache.size),
                  "waiting_for_clock": str(len(self._before_clock))}
        values.update({f"lost {topic}": str(n) for topic, n in sorted(lost_counts.items())})
        values.update({f"dropped {topic}": str(n) for topic, n in sorted(dropped_counts.items())})
        if self._gaps.uncounted():
            values["lost not counted (several publishers)"] = " ".join(self._gaps.uncounted())
        if self._snapshot is not None:
            values.update(snapshot_messages=str(len(self._snapshot)),
                          snapshot_bytes=str(self._snapshot.bytes))
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    # -- services -----------------------------------------------------------------------------

    def _srv_pause(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.set_parameters([Parameter("paused", value=True)])
        resp.success, resp.message = True, "paused"
        return resp

    def _srv_resume(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.set_parameters([Parameter("paused", value=False)])
        resp.success, resp.message = True, "recording"
        return resp

    def _srv_split(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        # what came before the request goes into the split it closes (_answer)
        resp.success, text = self._ask(lambda writer: writer.split().name)
        resp.message = f"closed {text}" if resp.success else text
        if resp.success:
            self.get_logger().info(f"closed split {text} (requested)")
        return resp

    def _srv_snapshot(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        """Write what the snapshot buffer holds as one split file."""
        if self._snapshot is None or self._writer is None:
            resp.success, resp.message = False, "not in snapshot mode (snapshot_mode:=true)"
            return resp
        items = self._snapshot.take()
        if not items:
            resp.success, resp.message = False, "nothing buffered yet"
            return resp

        def write(writer: BagWriter) -> str:
            self._write_batch(writer, items)
            return f"wrote {len(items)} message(s) into {writer.split().name}"

        resp.success, resp.message = self._ask(write)
        self.get_logger().info(resp.message)
        return resp

    def close(self) -> None:
        """Write what the cache holds, close the open split and write metadata.yaml, on the
        writer thread, and wait for it (run_node calls this on exit, once the callbacks have
        stopped)."""
        writer = self._writer
        if writer is None:
            return
        started = time.monotonic()
        if self._before_clock:  # no /clock ever came: kept, at time 0
            print(f"[bag_recorder] no /clock came: {len(self._before_clock)} message(s) "
                  "stored at time 0", file=sys.stderr)
            self._flush_before_clock(0)
        self._cache.close()  # the thread writes what is left, closes the bag, then ends
        self._thread.join()
        self._writer = None
        if self._snapshot is not None and len(self._snapshot):
            print(f"[bag_recorder] snapshot mode: {len(self._snapshot)} buffered "
                  "message(s) not written (no ~/snapshot after them)", file=sys.stderr)
        if not self._finished:
            print(f"[bag_recorder] error: {self._write_error}", file=sys.stderr)
            return
        print(f"[bag_recorder] wrote {writer.path}: {writer.message_count} messages in "
              f"{len(writer.closed_files)} file(s) ({time.monotonic() - started:.2f} s to close)",
              file=sys.stderr)


def main() -> int:
    return run_node(lambda: BagRecorder())


if __name__ == "__main__":
    sys.exit(main())
