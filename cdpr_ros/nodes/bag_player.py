"""bag_player: replay a rosbag2 bag (folder, .mcap or .db3) with the original timing.

The stored bytes are published as they are (raw publish), one scheduler thread sleeping on the
monotonic clock until each message is due. Topics whose type has no generated Python class here
are skipped with one warning that lists them. `topics:=[/cdpr/setpoint]` drives a live graph
from recorded setpoints.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Connection, QosDurability, QosReliability
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from cdpr_ros.bags import BagError, BagReader, absolute_topic, import_message_class
from cdpr_ros.ros.params import accepted, describe, rejected, topic_names_error
from cdpr_ros.ros.runner import run_node

VOLATILE_DEPTH = 1000  # publisher history for volatile topics: bursts aren't dropped locally
PAUSED_POLL = 0.1  # s
REALTIME_PRIORITY = 10  # SCHED_FIFO priority of the playback thread with realtime:=true
# s from "every subscriber matched" to the first message: a subscription counts once our writer
# has matched it, but its own reader accepts our samples only once it has matched our writer
# too (a separate discovery message); a sample sent before that is dropped by the reader and
# resent only if the writer still holds it, which a latched depth-1 topic no longer does
MATCH_GRACE = 0.5


class PlaybackClock:
    """Bag time <-> monotonic time, with rate changes and pauses (thread-safe)."""

    def __init__(self, bag_start: int, rate: float, paused: bool,
                 now: Callable[[], int] = time.monotonic_ns) -> None:
        self._now = now
        self._lock = threading.Lock()
        self.rate = rate
        self.paused = paused
        self._bag_anchor = bag_start
        self._wall_anchor = now()

    def bag_now(self) -> int:
        with self._lock:
            return self._bag_at(self._now())

    def _bag_at(self, wall: int) -> int:
        if self.paused:
            return self._bag_anchor
        return self._bag_anchor + int((wall - self._wall_anchor) * self.rate)

    def wall_due(self, stamp: int) -> int | None:
        """Monotonic ns when bag time ``stamp`` is due; None while paused."""
        with self._lock:
            if self.paused:
                return None
            return self._wall_anchor + int((stamp - self._bag_anchor) / self.rate)

    def restart(self, bag_start: int) -> None:
        with self._lock:
            self._bag_anchor, self._wall_anchor = bag_start, self._now()

    def _rebase(self) -> None:
        wall = self._now()
        self._bag_anchor, self._wall_anchor = self._bag_at(wall), wall

    def set_rate(self, rate: float) -> None:
        with self._lock:
            self._rebase()
            self.rate = rate

    def set_paused(self, paused: bool) -> None:
        with self._lock:
            self._rebase()
            self.paused = paused


class BagPlayer(Node):
    """Publishes a bag's messages with their recorded timing; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("bag_player")
        self._reject_reason = ""
        self._play_clock: PlaybackClock | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.error: str | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        try:
            self._declare()
        except ParameterException as exc:
            raise ValueError(self._reject_reason or str(exc)) from None
        gp = self.get_parameter
        if not gp("bag").value:
            raise ValueError("bag: give the bag folder or .mcap/.db3 file to play (-p bag:=PATH)")
        remap = _parse_remap(self._string_array("remap"))
        only = {absolute_topic(t) for t in self._string_array("topics")}
        self._loop = bool(gp("loop").value)
        self._exit_when_done = bool(gp("exit_when_done").value)
        self._clock_rate = float(gp("clock_rate").value)
        if gp("clock").value and gp("use_sim_time").value:
            raise ValueError("clock:=true publishes /clock; the player itself must not use "
                             "use_sim_time")
        self._bag = BagReader(gp("bag").value)
        try:
            self._setup(only, remap)
        except BaseException:
            self._bag.close()
            raise
        self._done_pub = self.create_publisher(Bool, "~/play_done", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.create_service(Trigger, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self._thread = threading.Thread(target=self._run, name="bag_player", daemon=True)
        self._thread.start()

    # -- parameters ---------------------------------------------------------------------------

    def _declare(self) -> None:
        ro = dict(read_only=True)
        self.declare_parameter("bag", "", describe(
            "bag folder (metadata.yaml, MCAP or sqlite3, versions 4-9) or a .mcap/.db3 file",
            **ro))
        self.declare_parameter("rate", 1.0, describe(
            "playback speed factor (may change while playing)", low=0.01, high=1000.0))
        self.declare_parameter("loop", False, describe("start over at the end"))
        self.declare_parameter("start_offset", 0.0, describe(
            "s after the bag's first message to start at", low=0.0, high=1e9, **ro))
        self.declare_parameter("duration", 0.0, describe(
            "s of the bag to play from start_offset (0: to the end)", low=0.0, high=1e9, **ro))
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, describe(
            "topics to play (bag names; empty: all)", **ro))
        self.declare_parameter("remap", Parameter.Type.STRING_ARRAY, describe(
            "topic renames, 'from:=to' each", **ro))
        self.declare_parameter("clock", False, describe(
            "publish rosgraph_msgs/Clock on /clock with the bag time", **ro))
        self.declare_parameter("clock_rate", 100.0, describe(
            "Hz of /clock messages; 0: one before each message", low=0.0, high=10000.0, **ro))
        self.declare_parameter("start_paused", False, describe(
            "wait for ~/resume before playing", **ro))
        self.declare_parameter("exit_when_done", True, describe(
            "exit when playback ends (never while loop is true)", **ro))
        self.declare_parameter("wait_for_subscribers", 0, describe(
            "start only once every topic with messages has this many subscribers (and "
            f"{MATCH_GRACE} s more, for their side of the match)",
            low=0, high=1000, integer=True, **ro))
        self.declare_parameter("realtime", False, describe(
            "run the playback thread SCHED_FIFO (priority 10) where the OS allows it (root, "
            "CAP_SYS_NICE or an rtprio limit): timing within about 1 ms on a loaded machine; "
            "it then sleeps without busy_wait", **ro))
        self.declare_parameter("busy_wait", 0.001, describe(
            "s before each message to busy-wait instead of sleeping: no wake-up latency on a "
            "loaded machine, for up to busy_wait x message rate of one core (0: always sleep)",
            low=0.0, high=0.01, **ro))
        self.declare_parameter("ack_timeout", 3.0, describe(
            "s to wait before exiting for reliable subscribers to acknowledge everything: a "
            "burst's lost samples are resent only while the player lives (Fast DDS acks at its "
            "3 s heartbeat; 0: exit at once)", low=0.0, high=60.0, **ro))

    def _string_array(self, name: str) -> list[str]:
        param = self.get_parameter_or(name, Parameter(name, Parameter.Type.STRING_ARRAY, []))
        return list(param.value or [])

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for param in params:
            reason = _check(param.name, param.value)
            if reason:
                self._reject_reason = f"{param.name}: {reason}"
                return rejected(self._reject_reason)
        for param in params:
            if param.name == "rate" and self._play_clock is not None:
                self._play_clock.set_rate(float(param.value))
                self._wake.set()
            elif param.name == "loop":
                self._loop = bool(param.value)
        return accepted()

    # -- set-up -------------------------------------------------------------------------------

    def _setup(self, only: set[str], remap: dict[str, str]) -> None:
        gp = self.get_parameter
        conns = self._bag.connections
        bag_topics = {absolute_topic(c.topic) for c in conns}
        if missing := sorted(only - bag_topics):
            self.get_logger().warning(f"topics not in the bag: {', '.join(missing)}")
        if unused := sorted(set(remap) - bag_topics):
            self.get_logger().warning(f"remap sources not in the bag: {', '.join(unused)}")
        self._pubs: dict[int, Publisher] = {}  # Connection.id -> publisher
        by_topic: dict[str, tuple[str, Publisher]] = {}
        skipped: dict[str, str] = {}
        for conn in conns:
            name = absolute_topic(conn.topic)
            if only and name not in only:
                continue
            msg_class = import_message_class(conn.msgtype)
            if msg_class is None:
                skipped[name] = conn.msgtype
                continue
            out = remap.get(name, name)
            if out in by_topic:
                msgtype, pub = by_topic[out]
                if msgtype != conn.msgtype:
                    skipped[name] = f"{conn.msgtype}, {out} already plays {msgtype}"
                    continue
            else:
                pub = self.create_publisher(msg_class, out, _playback_qos(conn))
                by_topic[out] = (conn.msgtype, pub)
            self._pubs[conn.id] = pub
        if skipped:
            self.get_logger().warning(
                f"skipping {len(skipped)} topic(s) whose type this Python cannot publish: "
                + ", ".join(f"{t} [{m}]" for t, m in sorted(skipped.items())))
        self.skipped = skipped
        self._conns = [c for c in conns if c.id in self._pubs]
        self._bag_pubs = [pub for _, pub in by_topic.values()]
        self._busy_pubs = list({id(self._pubs[c.id]): self._pubs[c.id] for c in self._conns
                                if c.msgcount}.values())
        bounds = self._bag.bounds()
        self._start = (bounds[0] if bounds else 0) + int(gp("start_offset").value * 1e9)
        duration = gp("duration").value
        self._stop_at = self._start + int(duration * 1e9) if duration > 0 else None
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE)) if gp("clock").value else None
        self._play_clock = PlaybackClock(self._start, float(gp("rate").value),
                                         bool(gp("start_paused").value))
        self._wait_subs = int(gp("wait_for_subscribers").value)
        self._ack_timeout = float(gp("ack_timeout").value)
        self._spin_ns = int(gp("busy_wait").value * 1e9)
        self._realtime = bool(gp("realtime").value)
        self.get_logger().info(
            f"playing {self._bag.path}: {len(self._conns)} topic(s)"
            f"{' [paused]' if self._play_clock.paused else ''}")

    # -- playback thread ----------------------------------------------------------------------

    def _run(self) -> None:
        if self._realtime:
            self._make_realtime()
        ok = False
        try:
            if self._wait_for_subscribers():
                count = 0
                while not self._stop.is_set():
                    count += self._play_once()
                    if not self._loop or self._stop.is_set() or not self._conns:
                        break
                ok = not self._stop.is_set()
                if ok:
                    self.get_logger().info(f"playback done: {count} message(s) published")
        except BagError as exc:
            self.error = str(exc)
            self.get_logger().error(self.error)
        except Exception as exc:  # a failing publish etc.: one line, then exit
            self.error = f"playback failed: {' '.join(str(exc).split()) or type(exc).__name__}"
            self.get_logger().error(self.error)
        if self._stop.is_set():
            return
        self._finish(ok)

    def _make_realtime(self) -> None:
        try:  # pid 0: this thread only
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        except (AttributeError, OSError) as exc:
            self.get_logger().warning(f"realtime: SCHED_FIFO not permitted ({exc}); playing "
                                      "with normal scheduling")
            return
        self._spin_ns = 0  # an RT thread wakes on time; spinning would only starve the core
        self.get_logger().info(f"playback thread runs SCHED_FIFO {REALTIME_PRIORITY}")

    def _finish(self, ok: bool) -> None:
        exiting = self._exit_when_done or self.error is not None
        try:
            self._done_pub.publish(Bool(data=ok))
            deadline = time.monotonic() + self._ack_timeout
            for pub in [*self._bag_pubs, self._done_pub] if exiting else []:
                left = deadline - time.monotonic()
                if left <= 0 or not pub.wait_for_all_acked(Duration(seconds=left)):
                    break
        except Exception:  # shutting down underneath us
            return
        if exiting and not self._stop.is_set():
            self.context.try_shutdown()

    def _wait_for_subscribers(self) -> bool:
        if not self._wait_subs:
            return True
        logged = False
        while not self._stop.is_set():
            waiting = [p.topic_name for p in self._busy_pubs
                       if p.get_subscription_count() < self._wait_subs]
            if not waiting:
                self._stop.wait(MATCH_GRACE)
                return not self._stop.is_set()
            if not logged:
                self.get_logger().info(f"waiting for {self._wait_subs} subscriber(s) on "
                                       + ", ".join(waiting))
                logged = True
            self._stop.wait(0.02)
        return False

    def _play_once(self) -> int:
        assert self._play_clock is not None
        self._play_clock.restart(self._start)
        self._next_clock = time.monotonic_ns()
        published = 0
        if not self._conns:
            return 0
        for conn, stamp, data in self._bag.messages(self._conns, self._start, self._stop_at):
            if not self._sleep_until(stamp):
                break
            if self._clock_pub is not None and self._clock_rate == 0:
                self._publish_clock(stamp)
            self._pubs[conn.id].publish(data)
            published += 1
        return published

    def _sleep_until(self, stamp: int) -> bool:
        """Wait until bag time ``stamp`` is due, publishing /clock meanwhile; False if stopped."""
        assert self._play_clock is not None
        period = int(1e9 / self._clock_rate) if self._clock_rate > 0 else 0
        while not self._stop.is_set():
            self._wake.clear()
            due = self._play_clock.wall_due(stamp)
            now = time.monotonic_ns()
            if due is not None and now >= due:
                return True
            clock_due = self._clock_pub is not None and period and due is not None
            if due is not None and due - now <= self._spin_ns and not (
                    clock_due and self._next_clock <= due):
                while time.monotonic_ns() < due:
                    pass
                return not self._stop.is_set()
            wait = PAUSED_POLL if due is None else (due - now - self._spin_ns) / 1e9
            if clock_due:
                if now >= self._next_clock:
                    self._publish_clock(self._play_clock.bag_now())
                    self._next_clock += period
                    if self._next_clock <= now:
                        self._next_clock = now + period
                wait = min(wait, (self._next_clock - now) / 1e9)
            self._wake.wait(max(wait, 0.0))
        return False

    def _publish_clock(self, stamp: int) -> None:
        assert self._clock_pub is not None
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(max(stamp, 0), 1_000_000_000)
        self._clock_pub.publish(msg)

    # -- services -----------------------------------------------------------------------------

    def _srv_pause(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        assert self._play_clock is not None
        self._play_clock.set_paused(True)
        self._wake.set()
        resp.success, resp.message = True, "paused"
        return resp

    def _srv_resume(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        assert self._play_clock is not None
        self._play_clock.set_paused(False)
        self._wake.set()
        resp.success, resp.message = True, "playing"
        return resp

    def close(self) -> None:
        """Stop the playback thread and close the bag (run_node calls this on exit)."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=3.0)
        self._bag.close()


def _check(name: str, value: Any) -> str:
    if name == "rate" and not (math.isfinite(value) and value > 0):
        return f"must be a positive factor, got {value}"
    if name in ("start_offset", "duration") and not (math.isfinite(value) and value >= 0):
        return f"must be >= 0 s, got {value}"
    if name == "remap" and value is not None:
        try:
            _parse_remap(value)
        except ValueError as exc:
            return str(exc)
    if name == "topics" and value is not None:
        return topic_names_error(value)
    return ""


def _parse_remap(rules: list[str]) -> dict[str, str]:
    remap: dict[str, str] = {}
    for rule in rules:
        src, sep, dst = rule.partition(":=")
        if not (sep and src.strip() and dst.strip()):
            raise ValueError(f"remap rule {rule!r} is not 'from:=to'")
        for name in (src, dst):
            try:
                validate_full_topic_name(absolute_topic(name.strip()))
            except Exception as exc:
                raise ValueError(f"remap rule {rule!r}: {' '.join(str(exc).split())}") from None
        remap[absolute_topic(src.strip())] = absolute_topic(dst.strip())
    return remap


def _playback_qos(conn: Connection) -> QoSProfile:
    """The recorded QoS: best effort only if every publisher was, transient-local if any was
    (keeping its depth, so late joiners get what a latched publisher would have sent)."""
    offered = list(getattr(conn.ext, "offered_qos_profiles", []) or [])
    best_effort = bool(offered) and all(q.reliability == QosReliability.BEST_EFFORT
                                        for q in offered)
    latched = [q for q in offered if q.durability == QosDurability.TRANSIENT_LOCAL]
    depth = (max(q.depth for q in latched) or 1) if latched else VOLATILE_DEPTH
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def main() -> int:
    node: list[BagPlayer] = []

    def make() -> BagPlayer:
        node.append(BagPlayer())
        return node[0]

    code = run_node(make)
    return 1 if code == 0 and node and node[0].error else code


if __name__ == "__main__":
    sys.exit(main())
