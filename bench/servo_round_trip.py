"""``python -m bench.servo_round_trip``: the hardware side's loop through the emulated servo bus
at 100 Hz and 500 Hz, and where each cycle's time goes (bus, estimator, DDS, controller).

Per rate, each a process of its installed executable on DDS kept on this host: the Protocol
2.0 emulator of ``tests/_dynamixel_emulator.py`` (test code, imported by path, run in its own
process) on a pty; ``servo_driver`` on it (``bus: dynamixel``, the real dynamixel-sdk,
``state_rate`` = the rate, ``expected_command_period`` = its period, autostart);
``state_estimator``; ``pid_controller`` (``control_rate`` = the rate, timer trigger);
``trajectory_publisher`` holding the calibration pose (the emulated drums do not turn under
current). After a warm-up, ``--duration`` s (15) are measured; then the next rate.

How each figure is measured (medians and 99th percentiles, ms):

- **the driver's own figures** (its ``/diagnostics``, ``cdpr/servo_driver``): a bus read
  (SYNC_READ of the four drives, lengths, forward kinematics for the workspace guard), a
  command's bus write (SYNC_WRITE of Goal Current; the first command after a hold releases
  it, several transactions with replies) and the **round trip**: from a command's
  stamp, which is the stamp of the state it was computed from and so the encoder sampling time
  (the SYNC_READ's start), to the end of its bus write, on the driver's ROS clock. Each report
  holds percentiles over the last 2 s; the figures are the medians over the reports within
  the measured window (the largest p99 is in the JSON);
- **the stages between the nodes**, from the DDS source timestamps (the publishing node's
  write time, set by Fast DDS on the system clock) of each message seen by an observer node
  in this process, matched by stamp: sampling -> ``cdpr/cable_states`` published (the driver's
  read and publish), -> ``cdpr/state`` published (one DDS hop, the estimator's executor and
  solve), -> ``cdpr/cable_forces`` published (one hop, the controller's executor and
  compute). The observer adds nothing to these (a hop to it is not in them; it takes its
  messages without an executor, see :class:`Observer`); its own figures are separate lines:
  one DDS hop (source -> its reader's reception timestamp, over the three topics) and
  sampling -> the command's reception there (the round trip with the observer's reader in
  place of the driver's);
- the last leg, command published -> written on the bus (one hop to the driver, its checks
  and the write), is the driver's round trip minus sampling -> command published: a
  difference of medians, no p99;
- estimator solve time p99 and controller compute p50 / p99 from their ``/diagnostics``;
- rates: messages stamped within the window over its length, and the nodes' own rates;
  missed periods from the nodes' cumulative counters (differences across the window);
- CPU, in cores over the window: each process (``/proc/<pid>/stat``, all its threads), the
  whole machine's busy time (``/proc/stat``) and the difference, the other work beside the
  graph. The load average (1 min) before each graph starts and over its window.

The emulator answers at once: no wire time is in any figure (a bus read still holds the
SDK's polling of the port, the pty and the emulator's own Python, in its process). The wire
time of one cycle at
1 Mbps and 4 Mbps (``results/servo_bus_timing.json``, ``python -m cdpr_ros.hardware.timing``)
is a separate line: a real bus adds it (and its adapter's latency). Each run records the
machine's load average: the nodes share its cores with whatever else runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, cast

import yaml

from bench.graph_env import cpu_seconds, isolated_env, machine_ticks
from bench.round_trip_figures import (
    CONTROLLER,
    DIAG_WINDOW_S,
    DRIVER,
    Report,
    Rows,
    diagnostic_figures,
    header_stamp_ns,
    markdown,
    stream_figures,
    summary_lines,
    wire_time,
)
from bench.servo_emulator import IDS, EmulatorProcess, serve_emulator
from cdpr_ros import progress
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "servo_round_trip.json"
RATES_HZ = (100.0, 500.0)
DURATION_S = 15.0
WARMUP_S = 5.0
START = [0.5, 0.0, 1.0]  # m, the calibration pose and the held setpoint
LATENCY_TIMER_MS = 50.0  # a reply is awaited 102 ms: a late one is a fault, not a timing
NODES = ("trajectory_publisher", "pid_controller", "state_estimator", "servo_driver")

STAGES: dict[str, str] = {
    "bus_read": "bus read: SYNC_READ of 4 drives + lengths + forward kinematics (driver)",
    "sample_to_cable_states": "sampling -> cable_states published (driver: read, publish)",
    "cable_states_to_state": "cable_states -> state published (DDS hop + estimator)",
    "estimator_solve": "of which estimator solve (its diagnostics: p99 only)",
    "state_to_command": "state -> command published (DDS hop + controller)",
    "controller_compute": "of which controller compute (its diagnostics)",
    "command_to_bus": "command published -> written on the bus (DDS hop + driver; "
                      "difference of medians)",
    "bus_write": "of which bus write: SYNC_WRITE of Goal Current (driver)",
    "round_trip": "round trip: sampling -> command written on the bus (driver)",
    "dds_hop": "one DDS hop, publish -> a reader's reception (observer, 3 topics)",
    "sample_to_command_at_observer": "sampling -> command received by the observer's reader",
}


# ------------------------------------------------------------------------ environment
def wait_for_load(max_load: float, timeout: float, log: Any) -> None:
    """Wait (up to ``timeout`` s) until the 1-minute load average is under ``max_load``."""
    end = time.monotonic() + timeout
    if (load := os.getloadavg()[0]) < max_load:
        return
    log(f"load average {load:.2f} >= {max_load:g}: waiting up to {timeout:g} s")
    while (load := os.getloadavg()[0]) >= max_load and time.monotonic() < end:
        time.sleep(5.0)
    log(f"load average {load:.2f}: going on")


# ------------------------------------------------------------------------ the run
class Observer:
    """An rclpy node in its own context that no executor spins: a thread takes what each of its
    subscriptions holds every ``POLL_S`` (rclpy's take, with the MessageInfo). A Python
    executor costs about 0.7 ms of CPU per message here, more than most stages it would
    measure; the DDS source and reception timestamps do not depend on when a message is taken.
    """

    POLL_S = 0.005

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("round_trip_observer", context=self.context)
        # deep enough for the messages of several polls (500 Hz: 2.5 per poll)
        self.qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        self.taps: list[tuple[Any, Rows]] = []
        self.diags: list[Report] = []
        self._diag_sub = self.node.create_subscription(DiagnosticArray, "/diagnostics",
                                                       lambda _: None, self.qos)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="observer", daemon=True)

    def tap(self, msg_type: Any, topic: str) -> Rows:
        """Subscribe ``topic`` raw (the stamp is read from the bytes, nothing deserialised);
        the list fills with its rows once :meth:`start` is called."""
        rows: Rows = []
        sub = self.node.create_subscription(msg_type, topic, lambda _: None, self.qos, raw=True)
        self.taps.append((sub, rows))
        return rows

    def start(self) -> None:
        self._thread.start()

    @staticmethod
    def _take(sub: Any) -> tuple[Any, dict[str, Any]] | None:
        with sub.handle:
            return cast("tuple[Any, dict[str, Any]] | None",
                        sub.handle.take_message(sub.msg_type, sub.raw))

    def _poll(self) -> None:
        while not self._stop.wait(self.POLL_S):
            for sub, rows in self.taps:
                while (got := self._take(sub)) is not None:
                    raw, info = got
                    rows.append((header_stamp_ns(raw), info["source_timestamp"],
                                 info["received_timestamp"]))
            while (got := self._take(self._diag_sub)) is not None:
                now = time.time_ns()
                for status in got[0].status:
                    self.diags.append((now, status.name,
                                       {kv.key: kv.value for kv in status.values}))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_rate(rate: float, env: dict[str, str], work: Path, duration: float, warmup: float,
             log: Any = print) -> dict[str, Any]:
    """The graph at ``rate`` Hz; its figures (one entry of the results' ``rates``)."""
    from cdpr_msgs.msg import CableForces, EndEffectorState
    from sensor_msgs.msg import JointState

    from cdpr_ros.orchestration.graph import Graph, NodeProcess, wait_until
    from cdpr_ros.ros.contract import CABLE_STATES_TOPIC, COMMAND_TOPIC, STATE_TOPIC

    period = 1.0 / rate
    load_before = os.getloadavg()  # before this graph starts (the 1-minute mean lags)
    with EmulatorProcess() as emulator, Graph() as graph, Observer() as observer:
        js, ees, cmd = (observer.tap(JointState, CABLE_STATES_TOPIC),
                        observer.tap(EndEffectorState, STATE_TOPIC),
                        observer.tap(CableForces, COMMAND_TOPIC))
        diags = observer.diags
        observer.start()
        bus_config = work / f"servo_bus_{rate:g}hz.yaml"
        bus_config.write_text(yaml.safe_dump({
            "port": emulator.port, "ids": list(IDS), "current_limit": 1.0,
            "latency_timer_ms": LATENCY_TIMER_MS}))
        params: dict[str, dict[str, Any]] = {
            "trajectory_publisher": {"trajectory": "hold", "goal": START},
            "pid_controller": {"control_rate": rate},
            "state_estimator": {},
            "servo_driver": {"bus": "dynamixel", "bus_config": str(bus_config),
                             "initial_position": START, "state_rate": rate,
                             "autostart": True, "expected_command_period": period}}
        nodes = {name: graph.add(NodeProcess(name, params=params[name], env=env,
                                             log_dir=work / f"{rate:g}hz"))
                 for name in NODES}

        def applying() -> bool:
            last = [v for _, n, v in diags if n == DRIVER]
            return bool(last) and int(last[-1].get("commands", 0)) > rate

        wait_until(applying, 60, f"servo_driver applying commands at {rate:g} Hz", graph,
                   poll=0.1)
        log(f"{rate:g} Hz: warm-up {warmup:g} s, then {duration:g} s")
        time.sleep(warmup)
        pids = {name: node.proc.pid for name, node in nodes.items() if node.proc is not None}
        pids["emulator"] = emulator.proc.pid
        load_start = os.getloadavg()
        cpu_start = {n: cpu_seconds(p) for n, p in pids.items()}
        own_start = sum(os.times()[:2])
        busy0, total0 = machine_ticks()
        t0, start = time.time_ns(), time.monotonic()
        while time.monotonic() < start + duration:
            graph.check_running()
            time.sleep(0.2)
        t1, span = time.time_ns(), time.monotonic() - start
        cpu = {n: round((cpu_seconds(p) - cpu_start[n]) / span, 3) for n, p in pids.items()}
        cpu["observer (this process)"] = round((sum(os.times()[:2]) - own_start) / span, 3)
        busy1, total1 = machine_ticks()
        machine = (busy1 - busy0) / max(total1 - total0, 1) * (os.cpu_count() or 1)
        cpu["machine, all work"] = round(machine, 3)
        cpu["other work on the machine"] = round(machine - sum(
            v for k, v in cpu.items() if k != "machine, all work"), 3)
        load_end = os.getloadavg()
        wait_until(lambda: any(t > t1 and n == CONTROLLER for t, n, _ in diags)
                   and any(t > t1 and n == DRIVER for t, n, _ in diags), 5,
                   "the reports after the window", graph, poll=0.05)
        rows = (list(js), list(ees), list(cmd))
        reports = list(diags)
        codes = graph.stop()
    streams = stream_figures(*rows, t0, t1)
    own = diagnostic_figures(reports, t0, t1)
    stages = {**streams["stages"], **own["stages"]}
    # the last leg: the driver's round trip less what reached the controller's publish
    rt, published = stages["round_trip"]["p50_ms"], stages.pop("sample_to_command_published")
    stages["command_to_bus"] = {
        "p50_ms": None if rt is None or published["p50_ms"] is None
        else round(rt - published["p50_ms"], 2), "p99_ms": None,
        "how": "driver round trip p50 - (sampling -> command published) p50"}
    return {
        "rate_hz": rate, "period_ms": round(period * 1e3, 3), "duration_s": round(span, 2),
        "warmup_s": warmup,
        "stages": {k: stages[k] for k in STAGES},
        "sample_to_command_published": published,
        "rates_hz": {**own["rates"], **streams["rates"]},
        "missed": {**own["missed"], "states_without_command": streams["states_without_command"]},
        "messages": streams["messages"],
        "cpu_cores": cpu,
        "loadavg_before_graph": [round(x, 2) for x in load_before],
        "loadavg_start": [round(x, 2) for x in load_start],
        "loadavg_end": [round(x, 2) for x in load_end],
        "exit_codes": codes,
        "graph": params | {"servo_bus": {"latency_timer_ms": LATENCY_TIMER_MS,
                                         "ids": list(IDS), "current_limit": 1.0}},
    }


def rate_stage(rate: float) -> str:
    """The progress stage of one rate's run."""
    return f"{rate:g} Hz"


def run(rates: tuple[float, ...] = RATES_HZ, duration: float = DURATION_S,
        warmup: float = WARMUP_S, env: dict[str, str] | None = None, max_load: float = 0.0,
        log: Any = print) -> dict[str, Any]:
    """Every rate in turn, each once the load average is under ``max_load`` (0: at once; at
    most 10 min of waiting); the results (as ``results/servo_round_trip.json`` holds them).
    ``env``: the nodes' environment; this process's rclpy must run in the same one."""
    env = isolated_env() if env is None else env
    runs = []
    with tempfile.TemporaryDirectory(prefix="cdpr-round-trip-") as tmp:
        for rate in rates:
            with progress.stage(rate_stage(rate)):
                if max_load > 0:
                    wait_for_load(max_load, 600.0, log)
                runs.append(run_rate(rate, env, Path(tmp), duration, warmup, log))
    return {
        "command": "python -m bench.servo_round_trip",
        "what": "the servo_driver -> state_estimator -> pid_controller -> servo_driver loop "
                "through the Dynamixel Protocol 2.0 emulator on a pty (real dynamixel-sdk)",
        "emulator": "answers at once: no wire time in any figure; a real bus adds wire_time_us "
                    "(and the USB adapter's latency)",
        "stages": STAGES,
        "wire_time_us": wire_time(),
        "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
        "rates": runs,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.servo_round_trip",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=DURATION_S, help="s per rate")
    parser.add_argument("--warmup", type=float, default=WARMUP_S, help="s per rate")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES_HZ), help="Hz")
    parser.add_argument("--out", default=str(RESULTS),
                        help="the JSON to write, the .md beside it ('' = print only)")
    parser.add_argument("--max-load", type=float, default=0.0,
                        help="before each rate, wait (up to 10 min) for a 1-minute load "
                             "average under this (0 = do not wait)")
    parser.add_argument("--serve-emulator", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve_emulator:
        return serve_emulator()
    if args.duration < 2 * DIAG_WINDOW_S or args.warmup < 0 \
            or not all(0 < r <= 1000 for r in args.rates):
        parser.error(f"--duration must be >= {2 * DIAG_WINDOW_S:g} s (the nodes' reports cover "
                     f"{DIAG_WINDOW_S:g} s), --warmup >= 0, --rates in (0, 1000] Hz")
    env = isolated_env()
    os.environ.update(env)  # this process's rclpy (the observer) in the same domain
    stages = [Stage(rate_stage(r), 1, "runs") for r in args.rates]
    with Progress("python -m bench.servo_round_trip", stages):
        result = run(tuple(args.rates), args.duration, args.warmup, env, args.max_load,
                     log=lambda text: progress.update(doing=text))
    table = markdown(result)
    print(table, end="")
    for line in summary_lines(result):
        print(line)
    if args.out:
        out = Path(args.out)
        write_results(out, result, markdown, command_line(
            "python -m bench.servo_round_trip", sys.argv[1:] if argv is None else argv))
        print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
