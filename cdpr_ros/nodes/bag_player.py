"""bag_player: replay a rosbag2 bag (folder, .mcap or .db3) with the original timing.

The stored bytes are published as they are (raw publish), one scheduler thread sleeping on the
monotonic clock until each message is due. Topics whose type has no generated Python class here
are skipped with one warning that lists them; a bag none of whose topics can play is an error
(``allow_nothing_to_play`` plays it anyway). `topics:=[/cdpr/setpoint]` drives a live graph
from recorded setpoints.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Connection, QosDurability, QosReliability
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from cdpr_ros.bags import (
    BagError,
    BagReader,
    PlaybackClock,
    absolute_topic,
    import_message_class,
    parse_remap,
    plan_playback,
    playback_window,
)
from cdpr_ros.ros.params import Param, ParameterTable, topic_names_error
from cdpr_ros.ros.runner import run_node

VOLATILE_DEPTH = 1000  # publisher history for volatile topics: bursts aren't dropped locally
PAUSED_POLL = 0.1  # s
REALTIME_PRIORITY = 10  # SCHED_FIFO priority of the playback thread with realtime:=true
# s from "every subscriber matched" to the first message: a subscription counts once our writer
# has matched it, but its own reader accepts our samples only once it has matched our writer
# too (a separate discovery message); a sample sent before that is dropped by the reader and
# resent only if the writer still holds it, which a latched depth-1 topic no longer does
MATCH_GRACE = 0.5

PARAMETERS = ParameterTable(
    Param("bag", "", "bag folder (metadata.yaml, MCAP or sqlite3, versions 4-9) or a "
          ".mcap/.db3 file", read_only=True),
    Param("rate", 1.0, "playback speed factor (may change while playing)", low=0.01,
          high=1000.0),
    Param("loop", False, "start over at the end"),
    Param("start_offset", 0.0, "time after the bag's first message to start at", unit="s",
          low=0.0, high=1e9, read_only=True),
    Param("duration", 0.0, "time of the bag to play from start_offset (0: to the end)",
          unit="s", low=0.0, high=1e9, read_only=True),
    Param("topics", [], "topics to play (bag names; empty: all)", array="string_array",
          read_only=True),
    Param("remap", [], "topic renames, 'from:=to' each", array="string_array", read_only=True),
    Param("clock", False, "publish rosgraph_msgs/Clock on /clock with the bag time",
          read_only=True),
    Param("clock_rate", 100.0, "rate of /clock messages; 0: one before each message",
          unit="Hz", low=0.0, high=10000.0, read_only=True),
    Param("start_paused", False, "wait for ~/resume before playing", read_only=True),
    Param("exit_when_done", True, "exit when playback ends (never while loop is true)",
          read_only=True),
    Param("wait_for_subscribers", 0, "start only once every topic with messages has this many "
          f"subscribers (and {MATCH_GRACE} s more, for their side of the match)", low=0,
          high=1000, read_only=True),
    Param("realtime", False, "run the playback thread SCHED_FIFO (priority "
          f"{REALTIME_PRIORITY}) where the OS allows it (root, CAP_SYS_NICE or an rtprio "
          "limit): timing within about 1 ms on a loaded machine; it then sleeps without "
          "busy_wait", read_only=True),
    Param("busy_wait", 0.001, "time before each message to busy-wait instead of sleeping: no "
          "wake-up latency on a loaded machine, for up to busy_wait x message rate of one core "
          "(0: always sleep)", unit="s", low=0.0, high=0.01, read_only=True),
    Param("ack_timeout", 3.0, "time to wait before exiting for reliable subscribers to "
          "acknowledge everything: a burst's lost samples are resent only while the player "
          "lives (Fast DDS acks at its 3 s heartbeat; 0: exit at once)", unit="s", low=0.0,
          high=60.0, read_only=True),
    Param("allow_nothing_to_play", False, "play (and end at once) a bag with topics none of "
          "which can be played (types this Python cannot publish, or none selected by topics); "
          "false: refuse it with an error naming them", read_only=True),
)


def _name_error(name: str) -> str:
    """rcl's reason a full topic name is invalid, or ''."""
    try:
        validate_full_topic_name(name)
    except Exception as exc:  # NameValidationException / InvalidTopicNameException
        return " ".join(str(exc).split())
    return ""


def validate(changes: dict[str, Any], values: dict[str, Any]) -> str | None:
    """What the table cannot check: a bag is given, remap rules and topic names are valid
    (reason named by parameter, or None)."""
    if "bag" in changes and not changes["bag"]:
        return "bag: give the bag folder or .mcap/.db3 file to play (-p bag:=PATH)"
    if "remap" in changes:
        try:
            parse_remap(changes["remap"], _name_error)
        except ValueError as exc:
            return f"remap: {exc}"
    if "topics" in changes and (reason := topic_names_error(changes["topics"])):
        return f"topics: {reason}"
    return None


class BagPlayer(Node):
    """Publishes a bag's messages with their recorded timing; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("bag_player")
        self._play_clock: PlaybackClock | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.error: str | None = None
        values = PARAMETERS.declare(self, validate=validate)
        PARAMETERS.bind(self, validate=validate, apply=self._apply)
        self._loop = bool(values["loop"])
        self._exit_when_done = bool(values["exit_when_done"])
        self._clock_rate = float(values["clock_rate"])
        if values["clock"] and self.get_parameter("use_sim_time").value:
            raise ValueError("clock:=true publishes /clock; the player itself must not use "
                             "use_sim_time")
        self._bag = BagReader(values["bag"])
        try:
            self._setup(values)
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

    def _apply(self, changes: dict[str, Any]) -> None:
        """Run-time changes (rate, loop), once rclpy has committed them."""
        for name, value in changes.items():
            if name == "rate" and self._play_clock is not None:
                self._play_clock.set_rate(float(value))
                self._wake.set()
            elif name == "loop":
                self._loop = bool(value)

    def _setup(self, values: dict[str, Any]) -> None:
        """Publishers per the playback plan, the time window and the clock."""
        conns = self._bag.connections
        plan = plan_playback(conns, {absolute_topic(t) for t in values["topics"]},
                             parse_remap(values["remap"], _name_error),
                             lambda msgtype: import_message_class(msgtype) is not None)
        if conns and not plan.outputs and not values["allow_nothing_to_play"]:
            if plan.skipped:
                why = "no type this Python can publish: " + ", ".join(
                    f"{t} [{m}]" for t, m in sorted(plan.skipped.items()))
            else:
                why = (f"topics {list(values['topics'])} selects none of its topics ("
                       + ", ".join(sorted({c.topic for c in conns})) + ")")
            raise ValueError(f"nothing to play in {values['bag']}: {why}; set "
                             f"allow_nothing_to_play:=true to play it anyway")
        if plan.missing:
            self.get_logger().warning(f"topics not in the bag: {', '.join(plan.missing)}")
        if plan.unused_remaps:
            self.get_logger().warning(
                f"remap sources not in the bag: {', '.join(plan.unused_remaps)}")
        by_topic = {out: self.create_publisher(import_message_class(msgtype), out,
                                               _playback_qos(conn))
                    for out, (msgtype, conn) in plan.outputs.items()}
        if plan.skipped:
            self.get_logger().warning(
                f"skipping {len(plan.skipped)} topic(s) whose type this Python cannot publish: "
                + ", ".join(f"{t} [{m}]" for t, m in sorted(plan.skipped.items())))
        # Connection.id -> publisher
        self._pubs: dict[int, Publisher] = {cid: by_topic[out] for cid, out in plan.routes.items()}
        self._conns = [c for c in conns if c.id in self._pubs]
        self._bag_pubs = list(by_topic.values())
        self._busy_pubs = list({id(self._pubs[c.id]): self._pubs[c.id] for c in self._conns
                                if c.msgcount}.values())
        self._start, self._stop_at = playback_window(self._bag.bounds(), values["start_offset"],
                                                     values["duration"])
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE)) if values["clock"] else None
        self._play_clock = PlaybackClock(self._start, float(values["rate"]),
                                         bool(values["start_paused"]))
        self._wait_subs = int(values["wait_for_subscribers"])
        self._ack_timeout = float(values["ack_timeout"])
        self._spin_ns = int(values["busy_wait"] * 1e9)
        self._realtime = bool(values["realtime"])
        self.get_logger().info(
            f"playing {self._bag.path}: {len(self._conns)} topic(s)"
            f"{' [paused]' if self._play_clock.paused else ''}")

    # -- playback thread ----------------------------------------------------------------------

    def _run(self) -> None:
        # Freeze the start-up heap (rclpy, numpy, rosbags: ~10^5 objects) out of the garbage
        # collector: a full collection traversing it stalls this thread by 1-3 ms, which is
        # what p99 playback timing measured once the package had grown a few modules.
        gc.collect()
        gc.freeze()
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
