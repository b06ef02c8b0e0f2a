"""``python -m bench.soak`` (``make soak``): the graph at 500 Hz with the recorder on, for minutes.

sim_node (``state_rate`` 500 Hz, ``expected_command_period`` 2 ms: watchdog at 5 ms, gaps
counted beyond 3 ms), pid_controller at 500 Hz, trajectory_publisher (the circle, restarted
each time it ends) and a bag_recorder recording ``/cdpr/state``, ``/cdpr/cable_forces`` and
``/cdpr/setpoint``, each a process of its installed executable, on DDS kept on this host.
Each node runs at its :data:`PRIORITIES` ``thread_priority`` (SCHED_FIFO, as ros2_control runs
its control loop; ``--no-realtime``: all on the normal scheduler, which on this 2-core machine
loses states and commands whenever other work takes the CPU for more than a period).
After a warm-up the run lasts ``--duration`` s (default 600) and writes ``results/soak.json``
and rewrites ``results/reliability.md`` (``tools/reliability_report.py``); the exit status is 1
if a target is missed.

How each figure is counted:

- **lost commands**: the sim's own count of commands that never arrived, from the gaps in the
  controller's publication sequence numbers (``commands_missing`` of its diagnostics,
  :mod:`cdpr_ros.safety.command_sequence`), and of commands that arrived twice
  (``commands_duplicated``), over the window: the differences of two of the sim's reports, each
  one process's counts at one moment. Every command received in the window must have been
  counted (one publisher: ``commands_uncounted`` unchanged), so *sent* (by the numbers) =
  received - duplicates + lost holds by construction; received = applied + rejected. (This
  replaced sent - applied - rejected from the controller's and the sim's counters taken at two
  "quiet moments": two processes' snapshots, which once counted -27.) The recorder is made to
  subscribe before the controller and the sim start (placeholder publishers), and it is checked
  to be complete: at the end the sim is stopped, the controller goes idle, and its own
  cumulative ``cycles`` (its diagnostics) must equal the commands in the bag, none of which the
  recorder counted lost.
- **rates**: messages in the bag whose header stamps (the sim's clock) fall in the measured
  window, over the window, against the nominal 500 Hz. A state the recorder missed counts as
  not published, so this is a lower bound on what the sim published.
- **gaps**: stamp intervals over 1.5 nominal periods in the bag (states, commands), and the
  sim's own ``gaps`` (commands further apart than 1.5 x ``expected_command_period`` at
  arrival) and ``watchdog_trips`` over the window.
- **RSS**: ``VmRSS`` of each node process after the warm-up and at the end (growth < 5 %).
- **CPU**: each node's CPU time over the window (``/proc/<pid>/stat``), in cores, the
  machine's busy fraction (``/proc/stat``) and what of it was neither the graph nor this
  observer process: other work on the machine.
- **tracking**: the distance of each state in the window from the reference at its stamp (the
  newest setpoint, carried by its velocity and acceleration): RMS and max.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.graph_env import cpu_seconds, isolated_env, machine_ticks, rss_bytes
from bench.soak_figures import (
    counter,
    latest_status,
    read_bag,
    stamps_ns,
    stream_figures,
    summary_lines,
    tracking,
)
from cdpr_ros import progress
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "soak.json"
REPORT = ROOT / "results" / "reliability.md"
RATE_HZ = 500.0
WARMUP_S = 10.0
COUNTED_WAIT_S = 5.0  # the sim counts commands again once it is told one publisher is left
CIRCLE_PERIOD_S = 10.0  # one circle; it is restarted as soon as it ends (2 s ramps)
TOPICS = ["/cdpr/state", "/cdpr/cable_forces", "/cdpr/setpoint"]
SAMPLE_EVERY_S = 5.0  # RSS / liveness samples during the run
TARGETS = {"lost_commands": 0, "rate_fraction": 0.995, "rss_growth": 0.05}
SIM = "cdpr/sim_node"
PID = "cdpr/pid_controller"
PRIORITIES = {"sim_node": 60, "pid_controller": 55, "bag_recorder": 50,
              "trajectory_publisher": 45}
"""thread_priority (SCHED_FIFO) of each node, the robot's loop highest (ros2_control runs its
loop at 50); ``--no-realtime`` runs every node on the normal scheduler."""


# ------------------------------------------------------------------------ the run
def controller_total(graph: Any, nodes: dict[str, Any], diags: list[tuple[float, Any]]
                     ) -> tuple[int | None, dict[str, int | None]]:
    """Stop the sim: the controller, without states, computes nothing more; its cumulative
    ``cycles`` once two of its reports agree is all it sent (None: no such diagnostics).
    Then every node stops; returns that count and the exit codes."""
    from cdpr_ros.orchestration.graph import wait_until

    codes: dict[str, int | None] = {"sim_node": nodes["sim_node"].stop()}
    stopped = time.monotonic()
    found: list[dict[str, str]] = []

    def idle() -> bool:
        reports = [{kv.key: kv.value for kv in s.values} for t, msg in list(diags)
                   if t > stopped + 0.2 for s in msg.status if s.name == PID]
        found[:] = reports[-1:]
        return len(reports) >= 2 and reports[-1].get("cycles") == reports[-2].get("cycles")

    try:
        wait_until(idle, 5.0, "two equal reports from the idle controller", poll=0.05)
        total = int(found[0]["cycles"]) if "cycles" in found[0] else None
    except TimeoutError:
        total = None  # a controller without diagnostics
    codes["pid_controller"] = nodes["pid_controller"].stop()
    time.sleep(0.5)  # the recorder takes the last samples
    codes["bag_recorder"] = nodes["bag_recorder"].stop(timeout=30.0)
    codes.update(graph.stop())
    return total, codes


def run_soak(duration: float, *, env: dict[str, str] | None = None,
             workdir: Path | None = None, warmup: float = WARMUP_S,
             log: Callable[[str], None] = print, realtime: bool = True) -> dict[str, Any]:
    """Run the soak for ``duration`` s after ``warmup`` s; the figures and targets (a dict,
    as results/soak.json holds it). The bag and node logs go to ``workdir`` (a temp dir,
    removed, if None). ``env``: the nodes' environment (:func:`isolated_env` if None; this
    process's rclpy must already run in the same one). ``realtime``: each node at its
    :data:`PRIORITIES` thread_priority, else all on the normal scheduler."""
    from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from cdpr_ros.bags.info import summarize
    from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, wait_until
    from cdpr_ros.ros.contract import COMMAND_QOS, SETPOINT_QOS, STATE_QOS

    env = isolated_env(log_prefix="cdpr-soak-log-") if env is None else env
    own_dir = workdir is None
    work = Path(tempfile.mkdtemp(prefix="cdpr-soak-")) if workdir is None else workdir
    bag_path = work / "bag"
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    period = 1.0 / RATE_HZ
    restart_every = CIRCLE_PERIOD_S + 2 * 2.0  # period + its two ramps (2 s each)
    nodes: dict[str, NodeProcess] = {}
    try:
        with Graph() as graph, GraphClient("soak_observer") as client:
            def add(name: str, params: dict[str, Any]) -> NodeProcess:
                priority = {"thread_priority": PRIORITIES[name]} if realtime else {}
                nodes[name] = graph.add(NodeProcess(name, env=env, log_dir=work,
                                                    params={**params, **priority}))
                return nodes[name]

            diags = client.collect(DiagnosticArray, "/diagnostics", deep)
            # The recorder subscribes to a topic once it has a publisher; these make it
            # subscribe to all three before the sim exists, so it is matched by every writer
            # long before the first state and the first command.
            placeholders = [client.publisher(CableForces, TOPICS[1], COMMAND_QOS),
                            client.publisher(EndEffectorState, TOPICS[0], STATE_QOS),
                            client.publisher(TrajectorySetpoint, TOPICS[2], SETPOINT_QOS)]
            add("bag_recorder", {"output": str(bag_path), "topics": TOPICS})
            add("trajectory_publisher", {"trajectory": "circle", "period": CIRCLE_PERIOD_S})
            add("pid_controller", {"control_rate": RATE_HZ})  # idle: no state yet

            def recorder_has(topic: str) -> bool:
                return any(i.node_name == "bag_recorder"
                           for i in client.node.get_subscriptions_info_by_topic(topic))

            wait_until(lambda: all(recorder_has(t) for t in TOPICS) and any(
                i.node_name == "pid_controller"
                for i in client.node.get_publishers_info_by_topic(TOPICS[1])), 60,
                "the recorder subscribed, the controller up", graph, poll=0.1)
            time.sleep(2.0)  # the recorder's readers matched by the controller's writer
            add("sim_node", {"state_rate": RATE_HZ, "expected_command_period": period,
                             "initial_position": [0.5, 0.0, 1.0], "marker_rate": 0.0})
            wait_until(lambda: (s := latest_status(diags, SIM)) is not None
                       and counter(s[1], "commands") > RATE_HZ, 60,
                       "the sim applying the controller's commands", graph, poll=0.1)
            for pub in placeholders:
                client.destroy_publisher(pub)
            next_restart = time.monotonic() + restart_every
            log(f"warm-up {warmup:g} s")
            progress.switch("warm-up")
            time.sleep(warmup)
            counting = time.monotonic()
            wait_until(lambda: (s := latest_status(diags, SIM)) is not None and s[0] > counting
                       and counter(s[1], "command_publishers") == 1, COUNTED_WAIT_S,
                       "the sim hearing one command publisher", graph, poll=0.05)

            pids = {name: node.proc.pid for name, node in nodes.items()
                    if node.proc is not None}
            start_mono, start_ns = time.monotonic(), time.time_ns()
            rss_start = {n: rss_bytes(pid) for n, pid in pids.items()}
            cpu_start = {n: cpu_seconds(pid) for n, pid in pids.items()}
            own0 = cpu_seconds(os.getpid())
            busy0, total0 = machine_ticks()
            load_start = os.getloadavg()
            sim_start = latest_status(diags, SIM)
            samples: list[dict[str, Any]] = []
            log(f"soak {duration:g} s at {RATE_HZ:g} Hz ...")
            progress.switch("soak")
            end = start_mono + duration
            next_sample = start_mono + SAMPLE_EVERY_S
            while (now := time.monotonic()) < end:
                graph.check_running()
                progress.update(completed=round(now - start_mono))
                if now >= next_restart:  # the circle again, from where it ended
                    client.trigger("/trajectory_publisher/restart")
                    next_restart += restart_every
                if now >= next_sample:
                    samples.append({"t_s": round(now - start_mono, 1), "rss_mb": {
                        n: round(rss_bytes(pid) / 2**20, 2) for n, pid in pids.items()}})
                    next_sample += SAMPLE_EVERY_S
                time.sleep(min(0.2, max(end - now, 0.0)))
            end_mono, end_ns = time.monotonic(), time.time_ns()
            progress.switch("figures")
            rss_end = {n: rss_bytes(pid) for n, pid in pids.items()}
            cpu_end = {n: cpu_seconds(pid) for n, pid in pids.items()}
            own1 = cpu_seconds(os.getpid())
            busy1, total1 = machine_ticks()
            load_end = os.getloadavg()
            ended = time.monotonic()
            wait_until(lambda: (s := latest_status(diags, SIM)) is not None and s[0] > ended,
                       5.0, "the sim's report after the window", graph, poll=0.05)
            sim_end = latest_status(diags, SIM)
            pid_end = latest_status(diags, PID)
            sent_by_controller, codes = controller_total(graph, nodes, diags)
        log("reading the bag ...")
        bag, received = read_bag(bag_path)
        recorder_lost_by_topic = summarize(bag_path).lost
    finally:
        if own_dir:
            shutil.rmtree(work, ignore_errors=True)

    assert sim_start is not None and sim_end is not None
    window = (start_ns, end_ns)
    states = bag["/cdpr/state"]
    cmd_received = received["/cdpr/cable_forces"]
    recorded = len(cmd_received)
    first, last = sim_start[1], sim_end[1]

    def delta(key: str) -> int:
        return counter(last, key) - counter(first, key)

    applied = delta("commands")
    rejected = {k[len("rejected_"):]: delta(k) for k in last if k.startswith("rejected_")}
    arrived = applied + sum(rejected.values())
    lost, duplicated, uncounted = (delta("commands_missing"), delta("commands_duplicated"),
                                   delta("commands_uncounted"))
    counted = delta("commands_counted")
    recorder_lost = recorder_lost_by_topic.get(TOPICS[1], 0)
    span = end_mono - start_mono
    cpu = {n: (cpu_end[n] - cpu_start[n]) / span for n in cpu_start}
    growth = {n: rss_end[n] / rss_start[n] - 1.0 for n in rss_start}
    busy = (busy1 - busy0) / max(total1 - total0, 1)
    observer = (own1 - own0) / span
    state_fig = stream_figures(stamps_ns(states), *window, RATE_HZ)
    command_fig = stream_figures(stamps_ns(bag["/cdpr/cable_forces"]), *window, RATE_HZ)
    result: dict[str, Any] = {
        "command": "python -m bench.soak" + ("" if duration == 600 else
                                             f" --duration {duration:g}"),
        "duration_s": span, "warmup_s": warmup, "nominal_rate_hz": RATE_HZ,
        "graph": {"sim_node": {"state_rate": RATE_HZ, "expected_command_period": period,
                               "command_timeout_s": float(sim_end[1].get("command_timeout",
                                                                         "nan"))},
                  "pid_controller": {"control_rate": RATE_HZ},
                  "trajectory_publisher": {"trajectory": "circle", "period": CIRCLE_PERIOD_S,
                                           "restarted_every_s": restart_every},
                  "bag_recorder": {"topics": TOPICS},
                  "thread_priority": PRIORITIES if realtime else "none (normal scheduler)"},
        "commands": {
            "sent": arrived - duplicated + lost, "received": arrived, "applied": applied,
            "lost": lost, "duplicated": duplicated, "uncounted": uncounted,
            "counted": counted, "window_s": sim_end[0] - sim_start[0],
            "recorded_whole_run": recorded, "sent_whole_run_by_controller": sent_by_controller,
            "recorder_counted_lost": recorder_lost,
            "rejected": sum(rejected.values()), "rejected_by_reason": rejected,
            "how": "sim_node's own counts between two of its reports around the window: lost = "
                   "commands that never arrived, by the gaps in the controller's publication "
                   "sequence numbers; duplicated = arrived twice; uncounted = received while "
                   "more than one publisher was matched (must be 0: then counted = received); "
                   "sent = received - duplicated + lost; received = applied + rejected. "
                   "The recorder is complete if it recorded all the controller's own "
                   "`cycles` of the run (counted once the sim stopped and it went idle) and "
                   "counted none lost"},
        "state_stream": state_fig, "command_stream": command_fig,
        "sim_window": dict(
            {k: counter(sim_end[1], k) - counter(sim_start[1], k)
             for k in ("commands", "rejected", "gaps", "watchdog_trips")},
            applied_hz=(counter(sim_end[1], "commands") - counter(sim_start[1], "commands"))
            / max(sim_end[0] - sim_start[0], 1e-9), between_reports_s=sim_end[0] - sim_start[0]),
        "tracking": tracking(states, bag["/cdpr/setpoint"], *window),
        "rss": {n: {"start_mb": rss_start[n] / 2**20, "end_mb": rss_end[n] / 2**20,
                    "growth": growth[n]} for n in rss_start},
        "rss_samples": samples,
        "cpu_cores": cpu,
        "machine": {"cpu_count": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
                    "busy_fraction": busy,
                    "observer_cores": observer,
                    "other_cores": busy * (os.cpu_count() or 1) - sum(cpu.values()) - observer,
                    "load_avg_start": load_start, "load_avg_end": load_end,
                    "platform": platform.platform(), "python": platform.python_version()},
        "diagnostics_at_end": {"sim_node": sim_end[1],
                               "pid_controller": None if pid_end is None else pid_end[1]},
        "exit_codes": codes,
    }
    result["targets"] = {
        "lost_commands_0": {"value": lost, "pass": lost == 0 and duplicated == 0
                            and uncounted == 0 and counted == arrived},
        "recorder_lost_0": {
            "value": None if sent_by_controller is None else sent_by_controller - recorded,
            "pass": sent_by_controller == recorded and recorder_lost == 0},
        "state_rate_99.5%": {"value": state_fig["fraction"],
                             "pass": state_fig["fraction"] >= TARGETS["rate_fraction"]},
        "command_rate_99.5%": {"value": command_fig["fraction"],
                               "pass": command_fig["fraction"] >= TARGETS["rate_fraction"]},
        "rss_growth_5%": {"value": max(growth.values()),
                          "pass": max(growth.values()) < TARGETS["rss_growth"]},
    }
    result["pass"] = all(t["pass"] for t in result["targets"].values())
    return result


# ------------------------------------------------------------------------ report
def write_report(path: Path, soak_json: Path) -> bool:
    """Rewrite ``path`` (results/reliability.md) with ``tools/reliability_report.py``, from the
    reliability tests' JSON and ``soak_json``; False if ``soak_json`` is not results/soak.json,
    whose figures the page quotes."""
    from tools.reliability_report import SOAK, write

    if soak_json.resolve() != SOAK.resolve():
        return False
    write(path)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=600.0, help="s, after the warm-up")
    parser.add_argument("--warmup", type=float, default=WARMUP_S, help="s")
    parser.add_argument("--no-realtime", action="store_true",
                        help="every node on the normal scheduler (default: PRIORITIES)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="the JSON to write")
    parser.add_argument("--report", default=str(REPORT),
                        help="the reliability page to rewrite ('' = none)")
    parser.add_argument("--keep", type=Path, help="keep the bag and node logs here")
    parser.add_argument("--from-json", type=Path,
                        help="no run: print and report the figures of this soak.json")
    args = parser.parse_args(argv)
    if args.from_json is not None:
        result = json.loads(args.from_json.read_text())
        for line in summary_lines(result):
            print(line)
        if args.report and write_report(Path(args.report), args.from_json):
            print(f"rewrote {args.report}")
        return 0 if result["pass"] else 1
    if args.duration <= 0 or args.warmup < 0:
        parser.error("--duration must be > 0 and --warmup >= 0")
    env = isolated_env()
    os.environ.update(env)  # this process's rclpy (the observer) in the same domain
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=False)
    stages = [Stage("start", 1, "graphs", weight=20.0),  # weights: about their seconds
              Stage("warm-up", args.warmup, "s"), Stage("soak", args.duration, "s"),
              Stage("figures", 1, "bags", weight=10.0 + args.duration / 30.0)]
    with Progress("python -m bench.soak", stages):
        progress.switch("start")
        result = run_soak(args.duration, env=env, workdir=args.keep, warmup=args.warmup,
                          realtime=not args.no_realtime,
                          log=lambda text: progress.update(doing=text))
    result = write_results(args.out, result, command=command_line(
        "python -m bench.soak", sys.argv[1:] if argv is None else argv))
    for line in summary_lines(result):
        print(line)
    print(f"wrote {args.out}")
    if args.report and write_report(Path(args.report), args.out):
        print(f"rewrote {args.report}")
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
