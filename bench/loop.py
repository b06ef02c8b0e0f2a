"""``python -m bench.loop``: the closed loop through the product's nodes against the bare
transport, in the same run (#16).

For each rate: the bare rclpy ping-pong of the same message types (``bench.pingpong``: the
baseline), then ``sim_node`` (real time, states at the rate) + a controller (``pid_controller``
or ``policy_controller`` with ``trpo``, at the rate, ``trigger`` timer or state; with state the
trajectory publisher answers each state, ``sync_to_state``) + ``trajectory_publisher``
(holding the start), each its own process, every node on the ``events`` or ``single``
executor (``CDPR_EXECUTOR``). An observer
here takes each command's middleware reception time; latency = that - the stamp of the state
the command was computed from (the command carries it), as the ping-pong's is reply reception
- the ping's stamp. Also: commands per second, states without a command. Medians and p99 over
the run; the ratios product / bare. Writes ``results/loop.json`` and ``results/loop.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.graph_env import ROOT, cpu_seconds, isolated_env
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results

RATES = (100.0, 500.0, 1000.0)
START = [0.5, 0.0, 1.0]


def stats(latencies_ns: list[int] | np.ndarray) -> dict[str, float]:
    lat = np.asarray(latencies_ns, dtype=np.float64) / 1e6
    if lat.size == 0:
        return {"p50_ms": float("nan"), "p99_ms": float("nan"), "count": 0}
    return {"p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
            "count": int(lat.size)}


def run_pingpong(rate: float, duration: float, env: dict[str, str]) -> dict[str, Any]:
    python = sys.executable
    pong = subprocess.Popen([python, "-m", "bench.pingpong", "pong"], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([python, "-m", "bench.pingpong", "ping", "--rate", str(rate),
                              "--duration", str(duration)], env=env, cwd=ROOT,
                             capture_output=True, text=True, timeout=duration + 90)
    finally:
        pong.send_signal(signal.SIGINT)
        try:
            pong.wait(10)
        except subprocess.TimeoutExpired:  # behind on a backlog at 1 kHz: no results to lose
            pong.kill()
            pong.wait()
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if "error" in result:
        raise RuntimeError(f"ping-pong at {rate} Hz: {result['error']}")
    return {**stats(result["latencies_ns"]), "sent": result["sent"],
            "states_without_command": result["unanswered"],
            "achieved_rate_hz": (result["sent"] - result["unanswered"]) / duration}


VARIANTS = ("pid/timer/events", "pid/state/events", "pid/timer/single", "trpo/timer/events",
            "pid/timer/events+composed", "pid/timer/events+arbiter",
            "pid/timer/events+recorder")
"""The default product runs: controller / trigger / executor (``CDPR_EXECUTOR`` of every node),
then extras: ``+composed`` (the three nodes in one ``compose`` process), ``+arbiter`` (the
controller's commands through ``command_arbiter``, one more hop), ``+recorder``
(``bag_recorder`` writing state, commands and setpoints alongside; ``bench.recorder`` runs
``+composed+recorder`` beside its floods)."""
EXTRAS = ("composed", "arbiter", "recorder")
CONTROLLERS = {"pid": ("pid_controller", {}),
               "trpo": ("policy_controller", {"policy": "trpo"})}


def run_product(rate: float, duration: float, env: dict[str, str], variant: str,
                workdir: Path, record_also: Sequence[str] = (),
                during: Callable[[float], None] | None = None) -> dict[str, Any]:
    """One run of the product's loop: ``variant`` is controller/trigger/executor[+extra...].
    With ``+recorder`` the recorder also records ``record_also`` (its bag: ``bag`` in the
    result, closed when this returns). ``during(duration)`` runs in the measured window instead
    of a sleep (a load beside the loop: ``bench.recorder``)."""
    controller, trigger, executor, extras = parse_variant(variant)
    env = {**env, "CDPR_EXECUTOR": executor}
    from cdpr_msgs.msg import CableForces, EndEffectorState
    from rclpy.serialization import deserialize_message

    from cdpr_ros.orchestration.graph import Graph, GraphClient, NodeProcess, composed, wait_until
    from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, STATE_QOS, STATE_TOPIC
    from cdpr_ros.ros.conversions import stamp_to_ns

    commands: list[tuple[int, int]] = []  # (command's stamp, its reception time) ns
    states: list[int] = []
    state_arrivals: list[int] = []  # a state's reception here - its stamp, ns
    with GraphClient("bench_loop_observer") as client, Graph() as graph:
        def on_command(raw: bytes, info: dict) -> None:
            stamp = stamp_to_ns(deserialize_message(raw, CableForces).header.stamp)
            commands.append((stamp, int(info["received_timestamp"])))

        def on_state(raw: bytes, info: dict) -> None:
            stamp = stamp_to_ns(deserialize_message(raw, EndEffectorState).header.stamp)
            states.append(stamp)
            state_arrivals.append(int(info["received_timestamp"]) - stamp)

        with client.lock:
            client.node.create_subscription(CableForces, COMMAND_TOPIC,
                                            on_command,  # type: ignore[arg-type]
                                            COMMAND_QOS, raw=True)  # with its MessageInfo
            client.node.create_subscription(EndEffectorState, STATE_TOPIC,
                                            on_state,  # type: ignore[arg-type]
                                            STATE_QOS, raw=True)

        nodes: dict[str, dict[str, Any]] = {}
        if "recorder" in extras:
            bag = workdir / f"bag-{rate:g}-{time.monotonic_ns()}"
            nodes["bag_recorder"] = {
                "topics": ["/cdpr/state", "/cdpr/cable_forces", "/cdpr/setpoint",
                           *record_also], "output": str(bag)}
        # trigger state pairs each state with the setpoint of its stamp: the trajectory
        # publisher then answers every state (sync_to_state), one more hop before the PID
        nodes["trajectory_publisher"] = {"trajectory": "hold", "goal": START,
                                         "sync_to_state": trigger == "state"}
        exe, extra = CONTROLLERS[controller]
        nodes[exe] = {"control_rate": rate, "trigger": trigger, **extra}
        if "arbiter" in extras:
            nodes[exe]["output_topic"] = f"cdpr/{controller}/cable_forces"
            nodes[exe]["controller_name"] = controller
            nodes["command_arbiter"] = {"controllers": [controller],
                                        "active_controller": controller}
        nodes["sim_node"] = {"state_rate": rate, "expected_command_period": 1.0 / rate,
                             "initial_position": START, "marker_rate": 0.0}
        procs: dict[str, NodeProcess] = {}
        if "composed" in extras:
            loop_nodes = {k: v for k, v in nodes.items() if k != "bag_recorder"}
            if "bag_recorder" in nodes:
                procs["bag_recorder"] = graph.add(NodeProcess(
                    "bag_recorder", env=env, log_dir=workdir, params=nodes["bag_recorder"]))
            procs["compose"] = graph.add(composed(
                loop_nodes, workdir / f"compose-{time.monotonic_ns()}.yaml", env=env,
                log_dir=workdir))
        else:
            for name, params in nodes.items():
                procs[name] = graph.add(NodeProcess(name, env=env, log_dir=workdir,
                                                    params=params))
        wait_until(lambda: len(commands) > rate, 90, "the loop closed", graph, poll=0.1)
        time.sleep(1.0)  # settled
        with client.lock:
            first = len(states)
            t0 = time.time_ns()
        cpu0 = {name: cpu_seconds(p.proc.pid) for name, p in procs.items() if p.proc}
        (during or time.sleep)(duration)
        cpu = {name: (cpu_seconds(p.proc.pid) - cpu0[name]) / duration
               for name, p in procs.items() if p.proc}
        with client.lock:
            t1 = time.time_ns()
            window = [s for s in states[first:] if t0 <= s <= t1]
            answered = {s for s, _ in commands}
            latencies = [r - s for s, r in commands if t0 <= s <= t1]
            to_state = state_arrivals[first:first + len(window)]
        graph.check_running()
    without = sum(1 for s in window if s not in answered)
    hop = stats(to_state)
    return {**stats(latencies), "states": len(window), "states_without_command": without,
            "achieved_rate_hz": (len(window) - without) / ((t1 - t0) / 1e9),
            "state_arrival_p50_ms": hop["p50_ms"], "state_arrival_p99_ms": hop["p99_ms"],
            "cpu_share": cpu, **({"bag": str(bag)} if "recorder" in extras else {})}


def median_run(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The runs' medians, figure by figure (counts and CPU shares too), and the runs."""
    out: dict[str, Any] = {}
    for key, value in runs[0].items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            median = float(np.median([r[key] for r in runs]))
            out[key] = int(round(median)) if isinstance(value, int) else median
        elif isinstance(value, dict):
            out[key] = {k: float(np.median([r[key][k] for r in runs])) for k in value}
    if len(runs) > 1:
        out["runs"] = runs
    return out


def parse_variant(variant: str) -> tuple[str, str, str, tuple[str, ...]]:
    """controller, trigger, executor and the extras of ``controller/trigger/executor[+x...]``."""
    base, *extras = variant.split("+")
    parts = base.split("/")
    if len(parts) != 3 or parts[0] not in CONTROLLERS or parts[1] not in ("timer", "state") \
            or parts[2] not in ("events", "single") or not set(extras) <= set(EXTRAS):
        raise ValueError(f"variant {variant!r}: expected controller/trigger/executor[+extra] "
                         f"with controller in {sorted(CONTROLLERS)}, trigger timer|state, "
                         f"executor events|single, extras of {', '.join(EXTRAS)}")
    return parts[0], parts[1], parts[2], tuple(extras)


def markdown(result: dict[str, Any]) -> str:
    info = result["machine"]
    runs = result.get("repeat", 1)
    lines = [f"Closed loop at each rate, {result['duration_s']:g} s each"
             + (f", median of {runs} runs (each repeat: the bare baseline, then every variant; "
                "the ratios are each run's against its repeat's baseline)" if runs > 1 else "")
             + f", {info['cpu']}, {info['cores']} cores (the normal scheduler for every process). "
             "Latency: a command's reception - the stamp of the state it answers.", "",
             "The state column: the state's reception here - its stamp (the sim's own delay "
             "and one hop; the ping's, stamped as it is sent, is the hop alone). CPU: the "
             "product's processes together over the run, in % of one core (per process in "
             "loop.json).", "",
             "| rate (Hz) | loop | p50 (ms) | p99 (ms) | state p50 / p99 (ms) | commands/s | "
             "states without a command | p50 / p99 over bare | CPU |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rates"]:
        bare = r["bare"]
        lines.append(f"| {r['rate_hz']:g} | bare rclpy ping-pong | {bare['p50_ms']:.2f} | "
                     f"{bare['p99_ms']:.2f} | – | {bare['achieved_rate_hz']:.0f} | "
                     f"{bare['states_without_command']} of {bare['sent']} | – | – |")
        for name, prod in r["product"].items():
            who, trigger, executor, extras = parse_variant(name)
            how = ", ".join([f"{trigger} trigger", executor, *extras])
            cpu = prod.get("cpu_share", {})
            lines.append(
                f"| {r['rate_hz']:g} | sim_node + {who} ({how}) | "
                f"{prod['p50_ms']:.2f} | {prod['p99_ms']:.2f} | "
                f"{prod['state_arrival_p50_ms']:.2f} / {prod['state_arrival_p99_ms']:.2f} | "
                f"{prod['achieved_rate_hz']:.0f} |"
                f" {prod['states_without_command']} of {prod['states']} | "
                f"x{prod['over_bare_p50']:.2f} / x{prod['over_bare_p99']:.2f}"
                f" | {100 * sum(cpu.values()):.0f} % |")
    return "\n".join(lines) + "\n"


def markdown_file(result: dict[str, Any]) -> str:
    """``results/loop.md`` (or another ``--out``'s) from its JSON: the command, then the table."""
    return f"# `{result['provenance']['command']}`\n\n" + markdown(result)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.loop", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=8.0, help="s per run")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES))
    parser.add_argument("--repeat", type=int, default=1,
                        help="runs of the baseline and every variant per rate (medians)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS),
                        help="product runs, each controller/trigger/executor (controller: "
                        f"{', '.join(CONTROLLERS)}; trigger: timer, state; executor: events, "
                        "single)")
    parser.add_argument("--out", default=str(ROOT / "results" / "loop"),
                        help="write <out>.json and <out>.md ('' for neither)")
    args = parser.parse_args(argv)
    import tempfile

    from bench.__main__ import machine

    env = isolated_env(log_prefix="cdpr-loop-log-")
    os.environ.update({k: env[k] for k in ("FASTRTPS_DEFAULT_PROFILES_FILE",
                                           "FASTDDS_DEFAULT_PROFILES_FILE",
                                           "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    workdir = Path(tempfile.mkdtemp(prefix="cdpr-loop-"))
    result: dict[str, Any] = {"machine": machine(), "duration_s": args.duration,
                              "repeat": args.repeat, "rates": []}
    per_rate = args.repeat * (1 + len(args.variants))  # the baseline and each variant
    stages = [Stage(f"{rate:g} Hz", per_rate, "runs") for rate in args.rates]
    with Progress("python -m bench.loop", stages) as bar:
        for rate in args.rates:
            bar.switch(f"{rate:g} Hz")
            bares: list[dict[str, Any]] = []
            runs: dict[str, list[dict[str, Any]]] = {v: [] for v in args.variants}
            for rep in range(args.repeat):  # each repeat: the baseline, then every variant
                bar.update(doing=f"run {rep + 1} of {args.repeat}: bare ping-pong")
                bares.append(run_pingpong(rate, args.duration, env))
                bar.advance()
                for variant in args.variants:
                    bar.update(doing=f"run {rep + 1} of {args.repeat}: {variant}")
                    run = run_product(rate, args.duration, env, variant, workdir)
                    run["over_bare_p50"] = run["p50_ms"] / bares[-1]["p50_ms"]
                    run["over_bare_p99"] = run["p99_ms"] / bares[-1]["p99_ms"]
                    runs[variant].append(run)
                    bar.advance()
            result["rates"].append({"rate_hz": rate, "bare": median_run(bares),
                                    "product": {v: median_run(r) for v, r in runs.items()}})
    text = markdown(result)
    print(text)
    if args.out:
        write_results(Path(f"{args.out}.json"), result, markdown_file,
                      command_line("python -m bench.loop", sys.argv[1:] if argv is None else argv))
        print(f"wrote {args.out}.json and {args.out}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
