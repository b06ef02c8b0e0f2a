"""The bare transport baseline of ``bench.loop``: two rclpy processes and nothing of ours.

``ping`` publishes an ``EndEffectorState`` stamped with the system clock at ``--rate`` (a
plain rclpy timer); ``pong`` answers each with a ``CableForces`` carrying that stamp, as a
controller answers a state; ``ping`` takes the reply's middleware reception time. Same message
types, QoS and DDS profile as the graph. ``ping`` prints one JSON line: the latencies (reply
reception - stamp, ns), states sent and replies received, the achieved rate.

    python -m bench.pingpong pong &
    python -m bench.pingpong ping --rate 500 --duration 10
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from cdpr_msgs.msg import CableForces, EndEffectorState
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, STATE_QOS, STATE_TOPIC
from cdpr_ros.ros.conversions import stamp_to_ns


def pong() -> int:
    node = rclpy.create_node("bench_pong")
    pub = node.create_publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)

    def answer(state: EndEffectorState) -> None:
        msg = CableForces(controller="pong")
        msg.header.stamp = state.header.stamp
        msg.tensions = [5.0, 5.0, 5.0, 5.0]
        pub.publish(msg)

    node.create_subscription(EndEffectorState, STATE_TOPIC, answer, STATE_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT / SIGTERM: done
        pass
    return 0


def ping(rate: float, duration: float, wait: float) -> int:
    node = rclpy.create_node("bench_ping")
    pub = node.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
    latencies: list[int] = []
    sent: list[int] = []
    replied: set[int] = set()

    def on_reply(raw: bytes, info: dict) -> None:
        from rclpy.serialization import deserialize_message

        stamp = stamp_to_ns(deserialize_message(raw, CableForces).header.stamp)
        replied.add(stamp)
        latencies.append(int(info["received_timestamp"]) - stamp)

    node.create_subscription(CableForces, COMMAND_TOPIC, on_reply,  # type: ignore[arg-type]
                             COMMAND_QOS, raw=True)  # raw with its MessageInfo
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end_wait = time.monotonic() + wait
    while pub.get_subscription_count() < 1 or node.count_publishers(COMMAND_TOPIC) < 1:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > end_wait:
            print(json.dumps({"error": "pong not found"}))
            return 1
    executor.spin_once(timeout_sec=1.0)  # matched both ways

    def tick() -> None:
        msg = EndEffectorState()
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        msg.tensions = [5.0, 5.0, 5.0, 5.0]
        sent.append(now)
        pub.publish(msg)

    timer = node.create_timer(1.0 / rate, tick)
    started = time.monotonic()
    while time.monotonic() < started + duration:
        executor.spin_once(timeout_sec=0.01)
    timer.cancel()
    stop = time.monotonic()
    while time.monotonic() < stop + 0.2:  # the last replies
        executor.spin_once(timeout_sec=0.01)
    print(json.dumps({"latencies_ns": latencies, "sent": len(sent),
                      "unanswered": len(set(sent) - replied),
                      "achieved_rate_hz": len(sent) / duration}))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.pingpong", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--wait", type=float, default=30.0, help="s to find the other side")
    args = parser.parse_args(argv)
    rclpy.init()
    try:
        return pong() if args.role == "pong" else ping(args.rate, args.duration, args.wait)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
