"""bag_player: replay a rosbag2 bag (folder, .mcap or .db3) with the original timing.

The stored bytes are published as they are (raw publish), one scheduler thread sleeping on the
monotonic clock until each message is due (:mod:`cdpr_ros.bags.scheduler`). Topics whose type
has no generated Python class here are skipped with one warning that lists them; a bag none of
whose topics can play is an error (``allow_nothing_to_play`` plays it anyway).
`topics:=[/cdpr/setpoint]` drives a live graph from recorded setpoints. The last line says per
topic what was published and acknowledged.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from functools import partial
from typing import Any

from cdpr_msgs.srv import Burst, PlayNext, Seek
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
    compile_regex,
    import_message_class,
    parse_remap,
    plan_playback,
    playback_window,
    regex_error,
)
from cdpr_ros.bags.playback import Delivery, delivery_report, poll_until, qos_words
from cdpr_ros.bags.scheduler import PlaybackScheduler
from cdpr_ros.ros.params import Param, ParameterTable, topic_names_error
from cdpr_ros.ros.runner import run_node

VOLATILE_DEPTH = 1000  # publisher history for volatile topics: bursts aren't dropped locally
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
    Param("bags", [], "more bags to play with bag, merged by time (folders or files)",
          array="string_array", read_only=True),
    Param("topics", [], "topics to play (bag names; empty and no regex: all)",
          array="string_array", read_only=True),
    Param("regex", "", "also play topics whose full bag name matches this regex "
          "(re.fullmatch; a relative name in the bag is taken from '/')", read_only=True),
    Param("exclude", "", "never play topics whose full bag name matches this regex "
          "(re.fullmatch; wins over topics and regex)", read_only=True),
    Param("delay", 0.0, "wait this long before playing (after wait_for_subscribers)", unit="s",
          low=0.0, high=3600.0, read_only=True),
    Param("playback_until_sec", 0.0, "stop at this bag time, seconds since the epoch as "
          "stamped (0: no limit; not with playback_until_nsec)", unit="s", low=0.0, high=1e11,
          read_only=True),
    Param("playback_until_nsec", 0, "stop at this bag time in nanoseconds (0: no limit)",
          unit="ns", low=0, high=2**62, read_only=True),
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
    Param("ack_timeout", 3.0, "time to wait at the end for reliable subscribers to "
          "acknowledge everything (the last line says which did): a burst's lost samples are "
          "resent only while the player lives (Fast DDS acks at its 3 s heartbeat; 0: do not "
          "wait)", unit="s", low=0.0, high=60.0, read_only=True),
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
    """What the table cannot check: a bag is given, remap rules, regexes and topic names are
    valid, one playback limit (reason named by parameter, or None)."""
    merged = {**values, **changes}
    if ("bag" in changes or "bags" in changes) and not merged["bag"] and not merged["bags"]:
        return "bag: give the bag folder or .mcap/.db3 file to play (-p bag:=PATH)"
    if merged["playback_until_sec"] and merged["playback_until_nsec"]:
        return "playback_until_sec and playback_until_nsec: give one of them, not both"
    if reason := regex_error(changes, ("regex", "exclude")):
        return reason
    if "remap" in changes:
        try:
            parse_remap(changes["remap"], _name_error)
        except ValueError as exc:
            return f"remap: {exc}"
    if "topics" in changes and (reason := topic_names_error(changes["topics"])):
        return f"topics: {reason}"
    return None


class BagPlayer(Node):
    """Publishes a bag's messages with their recorded timing (a :class:`PlaybackScheduler` on
    its own thread); see the module docstring."""

    def __init__(self) -> None:
        super().__init__("bag_player")
        self._stop = threading.Event()
        self.error: str | None = None
        values = PARAMETERS.declare(self, validate=validate)
        PARAMETERS.bind(self, validate=validate, apply=self._apply)
        self._loop = bool(values["loop"])
        self._exit_when_done = bool(values["exit_when_done"])
        if values["clock"] and self.get_parameter("use_sim_time").value:
            raise ValueError("clock:=true publishes /clock; the player itself must not use "
                             "use_sim_time")
        self._bags: list[BagReader] = []
        try:
            for path in [values["bag"], *values["bags"]] if values["bag"] else values["bags"]:
                self._bags.append(BagReader(path))
            self._scheduler = self._setup(values)
        except BaseException:
            for bag in self._bags:
                bag.close()
            raise
        self._done_pub = self.create_publisher(Bool, "~/play_done", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.create_service(Trigger, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(Seek, "~/seek", self._srv_seek)
        self.create_service(Burst, "~/burst", self._srv_burst)
        self.create_service(PlayNext, "~/play_next", self._srv_play_next)
        self._thread = threading.Thread(target=self._run, name="bag_player", daemon=True)
        self._thread.start()

    def _apply(self, changes: dict[str, Any]) -> None:
        """Run-time changes (rate, loop), once rclpy has committed them."""
        for name, value in changes.items():
            if name == "rate":
                self._scheduler.clock.set_rate(float(value))
                self._scheduler.wake()
            elif name == "loop":
                self._loop = bool(value)

    def _setup(self, values: dict[str, Any]) -> PlaybackScheduler:
        """Publishers per the playback plan, and the scheduler of the time window."""
        bag_conns = [bag.connections for bag in self._bags]
        names = ", ".join(str(bag.path) for bag in self._bags)
        plan = plan_playback(bag_conns, {absolute_topic(t) for t in values["topics"]},
                             parse_remap(values["remap"], _name_error),
                             lambda msgtype: import_message_class(msgtype) is not None,
                             compile_regex(values["regex"]), compile_regex(values["exclude"]))
        if any(bag_conns) and not plan.outputs and not values["allow_nothing_to_play"]:
            why = plan.why_nothing(values, [c.topic for conns in bag_conns for c in conns])
            raise ValueError(f"nothing to play in {names}: {why}; set "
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
            self.get_logger().warning(f"skipping {len(plan.skipped)} topic(s) whose type this "
                                      f"Python cannot publish: {plan.skipped_list()}")
        self._pubs: dict[tuple[int, int], Publisher] = {  # by (bag index, Connection.id)
            key: by_topic[out] for key, out in plan.routes.items()}
        self._conns = [[c for c in conns if (i, c.id) in self._pubs]
                       for i, conns in enumerate(bag_conns)]
        self._bag_pubs, self._routes = by_topic, plan.routes
        self._sent = dict.fromkeys(by_topic, 0)  # messages published per output topic
        busy = {plan.routes[(i, c.id)] for i, conns in enumerate(self._conns) for c in conns
                if c.msgcount}
        self._busy_pubs = [by_topic[t] for t in sorted(busy)]
        spans = [b for b in (bag.bounds() for bag in self._bags) if b is not None]
        bounds = (min(s for s, _ in spans), max(e for _, e in spans)) if spans else None
        start, stop_at = playback_window(bounds, values["start_offset"], values["duration"])
        until = (int(values["playback_until_nsec"])
                 or int(round(values["playback_until_sec"] * 1e9)))
        if until:
            stop_at = until if stop_at is None else min(stop_at, until)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE)) if values["clock"] else None
        clock = PlaybackClock(start, float(values["rate"]), bool(values["start_paused"]))
        scheduler = PlaybackScheduler(
            self._bags, self._conns, (start, stop_at), clock, self._publish,
            self._publish_clock if self._clock_pub is not None else None,
            float(values["clock_rate"]), int(values["busy_wait"] * 1e9), self._stop,
            self.get_logger().info)
        self._wait_subs = int(values["wait_for_subscribers"])
        self._delay = float(values["delay"])
        self._ack_timeout = float(values["ack_timeout"])
        self._realtime = bool(values["realtime"])
        self.get_logger().info(
            f"playing {names}: {sum(map(len, self._conns))} topic(s)"
            f"{' [paused]' if clock.paused else ''}")
        return scheduler

    # -- playback thread ----------------------------------------------------------------------

    def _run(self) -> None:
        """The playback thread: wait for subscribers and the delay, play (looping), finish."""
        scheduler = self._scheduler
        # Freeze the start-up heap (rclpy, numpy, rosbags: ~10^5 objects) out of the garbage
        # collector: a full collection traversing it stalls this thread by 1-3 ms, which is
        # what p99 playback timing measured once the package had grown a few modules.
        gc.collect()
        gc.freeze()
        if self._realtime:
            self._make_realtime(scheduler)
        ok = False
        try:
            if self._wait_for_subscribers() and not self._stop.wait(self._delay):
                while not self._stop.is_set():
                    scheduler.play_once()
                    if not self._loop or self._stop.is_set() or not any(self._conns):
                        break
                ok = not self._stop.is_set()
        except BagError as exc:
            self.error = str(exc)
            self.get_logger().error(self.error)
        except Exception as exc:  # a failing publish etc.: one line, then exit
            self.error = f"playback failed: {' '.join(str(exc).split()) or type(exc).__name__}"
            self.get_logger().error(self.error)
        scheduler.end_burst()
        if self._stop.is_set():
            return
        self._finish(ok)

    def _make_realtime(self, scheduler: PlaybackScheduler) -> None:
        try:  # pid 0: this thread only
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
        except (AttributeError, OSError) as exc:
            self.get_logger().warning(f"realtime: SCHED_FIFO not permitted ({exc}); playing "
                                      "with normal scheduling")
            return
        scheduler.spin_ns = 0  # an RT thread wakes on time; spinning would only starve the core
        self.get_logger().info(f"playback thread runs SCHED_FIFO {REALTIME_PRIORITY}")

    def _finish(self, ok: bool) -> None:
        exiting = self._exit_when_done or self.error is not None
        try:
            deadline = time.monotonic() + self._ack_timeout
            if ok or exiting:  # wait for the acks; say what each reader acknowledged
                line, complete = delivery_report(self._deliveries(deadline), self._ack_timeout)
                if ok:
                    getattr(self.get_logger(), "info" if complete else "warning")(line)
            self._done_pub.publish(Bool(data=ok))
            done = self._done_pub  # until a subscriber has it, a late one too (an empty bag
            if exiting:  # ends before anyone has matched), for at most ack_timeout
                poll_until({"done": lambda: done.get_subscription_count() > 0
                            and done.wait_for_all_acked(Duration())}, deadline, self._stop.wait)
        except Exception:  # shutting down underneath us
            return
        if exiting and not self._stop.is_set():
            self.context.try_shutdown()

    def _deliveries(self, deadline: float) -> list[Delivery]:
        """Per topic what was published, and acknowledged by ``deadline`` (monotonic s)."""
        reliable = {t: p for t, p in self._bag_pubs.items()
                    if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE}
        acked = poll_until({t: partial(p.wait_for_all_acked, Duration())
                            for t, p in reliable.items()}, deadline, self._stop.wait)
        return [Delivery(t, qos_words(p.qos_profile), self._sent[t], p.get_subscription_count(),
                         t in acked if t in reliable else None)
                for t, p in self._bag_pubs.items()]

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

    def _publish(self, index: int, conn: Connection, data: bytes) -> None:
        """Publish one message of bag ``index`` (raw bytes) on its output topic."""
        self._pubs[key := (index, conn.id)].publish(data)
        self._sent[self._routes[key]] += 1

    def burst(self, count: int) -> int:
        """Publish the next ``count`` messages now, while paused: how many were (fewer at the
        end of the bag; 0 when not paused or the playback is over)."""
        if not self._thread.is_alive():
            return 0
        return self._scheduler.burst(count)

    def _publish_clock(self, stamp: int) -> None:
        assert self._clock_pub is not None
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(max(stamp, 0), 1_000_000_000)
        self._clock_pub.publish(msg)

    # -- services -----------------------------------------------------------------------------

    def _srv_pause(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self._scheduler.clock.set_paused(True)
        self._scheduler.wake()
        resp.success, resp.message = True, "paused"
        return resp

    def _srv_resume(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self._scheduler.clock.set_paused(False)
        self._scheduler.wake()
        resp.success, resp.message = True, "playing"
        return resp

    def _srv_seek(self, req: Seek.Request, resp: Seek.Response) -> Seek.Response:
        resp.success = self._thread.is_alive()
        if resp.success:
            self._scheduler.seek(req.time.sec * 1_000_000_000 + req.time.nanosec)
        return resp

    def _srv_burst(self, req: Burst.Request, resp: Burst.Response) -> Burst.Response:
        resp.actually_burst = self.burst(int(req.num_messages))
        return resp

    def _srv_play_next(self, _req: PlayNext.Request,
                       resp: PlayNext.Response) -> PlayNext.Response:
        resp.success = self.burst(1) == 1
        return resp

    def close(self) -> None:
        """Stop the playback thread and close the bags (run_node calls this on exit)."""
        self._stop.set()
        self._scheduler.wake()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=3.0)
        for bag in self._bags:
            bag.close()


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
