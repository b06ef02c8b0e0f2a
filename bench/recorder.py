"""``python -m bench.recorder``: the recorder's highest sustained rate with nothing lost, while
a 1 kHz loop runs beside it (#16, item 3).

For each total rate: the 1 kHz loop of ``bench.loop`` (``sim_node`` + ``pid_controller`` +
``trajectory_publisher``, variant ``--variant``) with ``bag_recorder`` recording the loop's
topics and ``/bench/flood``; in the measured window ``--publishers`` processes
(``python -m bench.recorder publish``) each publish ``EndEffectorState`` on ``/bench/flood`` at
their share of the rate (the state topic's QoS: reliable, depth 5), each message numbered
(``frame_id`` = publisher, ``header.stamp`` = its sequence number). Once the graph stopped and
the bag is closed, the bag is read back: lost = published - recorded, per publisher, by
sequence number. Reported: the achieved publish rate, the messages lost, and the loop's figures
in the same window (commands/s, states without a command) against the loop without the flood;
then each rate again with the recorder alone (no loop, only the flood recorded).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.graph_env import ROOT, isolated_env
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results

FLOOD_TOPIC = "/bench/flood"
RATES = (2_000.0, 5_000.0, 10_000.0, 20_000.0, 50_000.0)


def publish(rate: float, duration: float, name: str) -> int:
    """One flood publisher: waits for a subscriber, publishes ``rate`` msg/s for ``duration``
    s in 1 ms batches, then waits for the acknowledgements; prints one JSON line."""
    import rclpy
    from cdpr_msgs.msg import EndEffectorState

    from cdpr_ros.ros.contract import STATE_QOS

    rclpy.init()
    node = rclpy.create_node(f"bench_flood_{name}")
    pub = node.create_publisher(EndEffectorState, FLOOD_TOPIC, STATE_QOS)
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    msg = EndEffectorState()
    msg.header.frame_id = name
    msg.cable_lengths = [1.0, 1.0, 1.0, 1.0]
    msg.tensions = [5.0, 5.0, 5.0, 5.0]
    sent = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < duration:
        due = int(elapsed * rate)
        while sent < due:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(sent, 1_000_000_000)
            pub.publish(msg)
            sent += 1
        time.sleep(0.001)
    achieved = sent / (time.perf_counter() - start)
    pub.wait_for_all_acked()
    print(json.dumps({"name": name, "sent": sent, "achieved_hz": achieved}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def flood_counts(bag: Path) -> dict[str, set[int]]:
    """Sequence numbers recorded on the flood topic, per publisher."""
    from cdpr_msgs.msg import EndEffectorState
    from rclpy.serialization import deserialize_message

    from cdpr_ros.bags.reader import BagReader

    seen: dict[str, set[int]] = {}
    with BagReader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic != FLOOD_TOPIC:
                continue
            msg = deserialize_message(raw, EndEffectorState)
            seen.setdefault(msg.header.frame_id, set()).add(
                msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    return seen


def run_rate(total: float, publishers: int, duration: float, env: dict[str, str],
             variant: str | None, workdir: Path) -> dict[str, Any]:
    """One flood at ``total`` msg/s beside the loop of ``variant`` (None: the recorder alone)."""
    from bench.loop import run_product

    reports: list[dict[str, Any]] = []

    def flood(window: float) -> None:
        procs = [subprocess.Popen(
            [sys.executable, "-m", "bench.recorder", "publish", "--rate", str(total / publishers),
             "--duration", str(window), "--name", f"p{i}"], env=env, cwd=ROOT,
            stdout=subprocess.PIPE, text=True) for i in range(publishers)]
        for proc in procs:
            out, _ = proc.communicate(timeout=window + 120)
            reports.append(json.loads(out.strip().splitlines()[-1]))

    if variant is None:
        loop: dict[str, Any] = {}
        bag = workdir / f"alone-{total:.0f}-{time.monotonic_ns()}"
        from cdpr_ros.orchestration.graph import Graph, NodeProcess

        with Graph() as graph:
            graph.add(NodeProcess("bag_recorder", env=env, log_dir=workdir, params={
                "topics": [FLOOD_TOPIC], "output": str(bag)}))
            flood(duration)  # each publisher waits for the recorder's subscription first
            graph.check_running()
    else:
        loop = run_product(1000.0, duration, env, variant, workdir, record_also=[FLOOD_TOPIC],
                           during=flood)
        bag = Path(loop.pop("bag"))
    seen = flood_counts(bag)
    sent = sum(r["sent"] for r in reports)
    recorded = sum(len(seen.get(r["name"], ())) for r in reports)
    return {"rate_hz": total, "publishers": publishers, "sent": sent, "recorded": recorded,
            "lost": sent - recorded, "achieved_publish_hz": sum(r["achieved_hz"] for r in reports),
            "loop": loop}


def markdown(result: dict[str, Any]) -> str:
    info = result["machine"]
    base = result["loop_alone"]
    lines = [f"The recorder beside a 1 kHz loop (`{result['variant']}`), {info['cpu']}, "
             f"{info['cores']} cores; `EndEffectorState` floods from {result['publishers']} "
             f"publisher processes, {result['duration_s']:g} s per rate. Lost: published - "
             "recorded (by sequence number, from the bag). The loop alone (recorder on, no "
             f"flood): {base['achieved_rate_hz']:.0f} commands/s, "
             f"{base['states_without_command']} of {base['states']} states without a "
             "command.", "",
             "| flood (msg/s) | achieved publish rate (msg/s) | published | lost | "
             "loop commands/s | loop states without a command |",
             "|---|---|---|---|---|---|"]
    for r in result["rates"]:
        loop = r["loop"]
        lines.append(f"| {r['rate_hz']:.0f} | {r['achieved_publish_hz']:.0f} | {r['sent']} | "
                     f"{r['lost']} | {loop['achieved_rate_hz']:.0f} | "
                     f"{loop['states_without_command']} of {loop['states']} |")
    lines += ["", "The recorder alone (no loop), recording only the flood:", "",
              "| flood (msg/s) | achieved publish rate (msg/s) | published | lost |",
              "|---|---|---|---|"]
    lines += [f"| {r['rate_hz']:.0f} | {r['achieved_publish_hz']:.0f} | {r['sent']} | "
              f"{r['lost']} |" for r in result["alone"]]
    lines.append("")
    for label, rows in (("beside the loop", result["rates"]), ("alone", result["alone"])):
        clean = [r["achieved_publish_hz"] for r in rows if r["lost"] == 0]
        lines.append(f"Highest rate with 0 lost, {label}: {max(clean):.0f} msg/s." if clean
                     else f"Every rate lost messages {label}.")
    return "\n".join(lines).rstrip() + "\n"


def markdown_file(result: dict[str, Any]) -> str:
    """``results/recorder.md`` from its JSON."""
    return f"# `{result['provenance']['command']}`\n\n" + markdown(result)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["publish"]:
        p = argparse.ArgumentParser(prog="python -m bench.recorder publish")
        p.add_argument("--rate", type=float, required=True)
        p.add_argument("--duration", type=float, required=True)
        p.add_argument("--name", required=True)
        a = p.parse_args(argv[1:])
        return publish(a.rate, a.duration, a.name)
    parser = argparse.ArgumentParser(prog="python -m bench.recorder", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES))
    parser.add_argument("--publishers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=5.0, help="s per rate")
    parser.add_argument("--variant", default="pid/timer/events+composed+recorder")
    parser.add_argument("--out", default=str(ROOT / "results" / "recorder"),
                        help="write <out>.json and <out>.md ('' for neither)")
    args = parser.parse_args(argv)
    if "recorder" not in args.variant.split("+"):
        parser.error("--variant must have +recorder")
    import os

    from bench.__main__ import machine
    from bench.loop import run_product

    env = isolated_env(log_prefix="cdpr-recorder-log-")
    os.environ.update({k: env[k] for k in ("FASTRTPS_DEFAULT_PROFILES_FILE",
                                           "FASTDDS_DEFAULT_PROFILES_FILE",
                                           "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    workdir = Path(tempfile.mkdtemp(prefix="cdpr-recorder-"))
    stages = [Stage("the loop alone", 1, "runs"),
              *(Stage(f"flood {rate:.0f} msg/s", 2, "runs") for rate in args.rates)]
    with Progress("python -m bench.recorder", stages) as bar:
        bar.switch("the loop alone")
        alone = run_product(1000.0, args.duration, env, args.variant, workdir)
        alone.pop("bag")
        result: dict[str, Any] = {"machine": machine(), "variant": args.variant,
                                  "publishers": args.publishers, "duration_s": args.duration,
                                  "loop_alone": alone, "rates": [], "alone": []}
        for rate in args.rates:
            bar.switch(f"flood {rate:.0f} msg/s")
            bar.update(doing="beside the loop")
            result["rates"].append(run_rate(rate, args.publishers, args.duration, env,
                                            args.variant, workdir))
            bar.advance(doing="the recorder alone")
            result["alone"].append(run_rate(rate, args.publishers, args.duration, env, None,
                                            workdir))
    text = markdown(result)
    print(text)
    if args.out:
        write_results(Path(f"{args.out}.json"), result, markdown_file,
                      command_line("python -m bench.recorder", argv))
        print(f"wrote {args.out}.json and {args.out}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
