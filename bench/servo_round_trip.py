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
import importlib.util
import json
import os
import platform
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import numpy as np
import yaml

from bench.graph_env import cpu_seconds, isolated_env, machine_ticks

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "servo_round_trip.json"
EMULATOR = ROOT / "tests" / "_dynamixel_emulator.py"
WIRE_TIMING = ROOT / "results" / "servo_bus_timing.json"
RATES_HZ = (100.0, 500.0)
DURATION_S = 15.0
WARMUP_S = 5.0
IDS = (1, 2, 3, 4)
START = [0.5, 0.0, 1.0]  # m, the calibration pose and the held setpoint
LATENCY_TIMER_MS = 50.0  # a reply is awaited 102 ms: a late one is a fault, not a timing
WIRE_BAUDRATES = (1_000_000, 4_000_000)
DIAG_WINDOW_S = 2.0  # the driver's and controller's loop statistics cover this much
DRIVER, ESTIMATOR, CONTROLLER = "cdpr/servo_driver", "cdpr/state_estimator", "cdpr/pid_controller"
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


# ------------------------------------------------------------------------ the emulator
def emulator_module() -> ModuleType:
    """``tests/_dynamixel_emulator.py`` (test code, not installed), imported by path."""
    spec = importlib.util.spec_from_file_location("_dynamixel_emulator", EMULATOR)
    if spec is None or spec.loader is None or not EMULATOR.is_file():
        raise FileNotFoundError(f"the Dynamixel emulator is not there: {EMULATOR} "
                                "(run this from a checkout)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def serve_emulator() -> int:
    """``--serve-emulator``: the emulated drives on a pty; prints its path, serves until
    stdin closes (its own process: it shares no interpreter lock with the observer)."""
    with emulator_module().DynamixelEmulator(IDS) as emulator:
        print(emulator.port, flush=True)
        sys.stdin.read()
    return 0


class EmulatorProcess:
    """``--serve-emulator`` as a child process; :attr:`port` is the pty to open."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.servo_round_trip", "--serve-emulator"], cwd=ROOT,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.port = self.proc.stdout.readline().strip()
        if not self.port:
            self.close()
            raise RuntimeError(f"the emulator process exited (rc={self.proc.poll()}) "
                               "without a port")

    def close(self) -> None:
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            self.proc.stdin.close()
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


# ------------------------------------------------------------------------ the figures
def header_stamp_ns(raw: bytes) -> int:
    """The header stamp (ns) of a serialised message whose first field is a std_msgs/Header:
    after the 4-byte CDR encapsulation (byte 1: 1 little-endian, 0 big-endian), int32 sec and
    uint32 nanosec."""
    sec, nanosec = struct.unpack_from("<iI" if raw[1] & 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


Rows = list[tuple[int, int, int]]
"""(header stamp, DDS source timestamp, DDS reception timestamp), ns each."""


def by_stamp(rows: Rows, t0: int, t1: int) -> dict[int, tuple[int, int]]:
    """(source, reception) of the rows stamped within [t0, t1), by stamp (the first of a
    repeated stamp)."""
    out: dict[int, tuple[int, int]] = {}
    for stamp, source, received in rows:
        if t0 <= stamp < t1 and stamp not in out:
            out[stamp] = (source, received)
    return out


def spread(values_ns: list[int] | np.ndarray, how: str) -> dict[str, Any]:
    """Median, 99th percentile and max of intervals given in ns, as ms (2 decimals)."""
    v = np.asarray(values_ns, dtype=np.float64) * 1e-6
    if v.size == 0:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None, "n": 0, "how": how}
    p50, p99 = np.percentile(v, (50.0, 99.0))
    return {"p50_ms": round(float(p50), 2), "p99_ms": round(float(p99), 2),
            "max_ms": round(float(v.max()), 2), "n": int(v.size), "how": how}


def stream_figures(js: Rows, ees: Rows, cmd: Rows, t0: int, t1: int) -> dict[str, Any]:
    """The stages between the nodes, the observer's own figures and the message rates, from
    the observer's rows of ``cdpr/cable_states``, ``cdpr/state``, ``cdpr/cable_forces``."""
    s, e, c = by_stamp(js, t0, t1), by_stamp(ees, t0, t1), by_stamp(cmd, t0, t1)
    source = "DDS source timestamps, matched by stamp"
    stages = {
        "sample_to_cable_states": spread([s[k][0] - k for k in s], source),
        "cable_states_to_state": spread([e[k][0] - s[k][0] for k in e if k in s], source),
        "state_to_command": spread([c[k][0] - e[k][0] for k in c if k in e], source),
        "sample_to_command_published": spread([c[k][0] - k for k in c], source),
        "dds_hop": spread([r - p for rows in (s, e, c) for p, r in rows.values()],
                          "reception - source timestamp at the observer"),
        "sample_to_command_at_observer": spread([c[k][1] - k for k in c],
                                                "reception timestamp - stamp"),
    }
    span = (t1 - t0) * 1e-9
    rates = {"cable_states_hz": len(s) / span, "state_hz": len(e) / span,
             "commands_hz": len(c) / span}
    return {"stages": stages, "rates": {k: round(v, 1) for k, v in rates.items()},
            "states_without_command": sum(1 for k in e if k not in c),
            "messages": {"cable_states": len(s), "state": len(e), "commands": len(c)}}


Report = tuple[int, str, dict[str, str]]
"""(reception time ns, status name, values) of one /diagnostics status."""


def reports_of(diags: list[Report], name: str, t0: int, t1: int) -> list[dict[str, str]]:
    """Values of the reports of ``name`` received in [t0, t1]."""
    return [values for t, n, values in diags if n == name and t0 <= t <= t1]


def bracket(diags: list[Report], name: str, t0: int, t1: int
            ) -> tuple[tuple[int, dict[str, str]], tuple[int, dict[str, str]]]:
    """The last report of ``name`` at or before ``t0`` and the first at or after ``t1``."""
    mine = [(t, values) for t, n, values in diags if n == name]
    before = [r for r in mine if r[0] <= t0]
    after = [r for r in mine if r[0] >= t1]
    if not before or not after:
        raise RuntimeError(f"no {name} report before the window and after it")
    return before[-1], after[0]


def window_percentiles(reports: list[dict[str, str]], key: str) -> dict[str, Any]:
    """Medians over the reports of their ``<key>_p50_ms`` and ``<key>_p99_ms``, and the largest
    p99. A report whose window held no sample (both 0: a LoopStats with no cycle) is left out."""
    pairs = [(float(r[f"{key}_p50_ms"]), float(r[f"{key}_p99_ms"])) for r in reports]
    pairs = [p for p in pairs if p != (0.0, 0.0)]
    how = "median over the reports of their 2 s window's percentiles"
    if not pairs:
        return {"p50_ms": None, "p99_ms": None, "p99_max_ms": None, "reports": 0, "how": how}
    p50, p99 = np.array(pairs).T
    return {"p50_ms": round(float(np.median(p50)), 2), "p99_ms": round(float(np.median(p99)), 2),
            "p99_max_ms": round(float(p99.max()), 2), "reports": len(pairs), "how": how}


def diagnostic_figures(diags: list[Report], t0: int, t1: int) -> dict[str, Any]:
    """The nodes' own figures over the window: loop percentiles, rates, missed periods."""
    inside = int(DIAG_WINDOW_S * 1e9)  # reports whose own window lies inside ours
    driver = reports_of(diags, DRIVER, t0 + inside, t1)
    controller = reports_of(diags, CONTROLLER, t0 + inside, t1)
    estimator = reports_of(diags, ESTIMATOR, t0 + inside, t1)
    if not (driver and controller and estimator):
        raise RuntimeError("missing /diagnostics reports within the window: driver "
                           f"{len(driver)}, controller {len(controller)}, estimator "
                           f"{len(estimator)}")
    solve = np.array([float(r["solve_time_p99_us"]) * 1e-3 for r in estimator
                      if r["solve_time_p99_us"] != "none"])
    stages = {
        "bus_read": window_percentiles(driver, "read"),
        "bus_write": window_percentiles(driver, "write"),
        "round_trip": window_percentiles(driver, "round_trip"),
        "controller_compute": window_percentiles(controller, "compute"),
        "estimator_solve": {"p50_ms": None,
                            "p99_ms": round(float(np.median(solve)), 2) if solve.size else None,
                            "p99_max_ms": round(float(solve.max()), 2) if solve.size else None,
                            "reports": len(estimator),
                            "how": "median over the reports of solve_time_p99_us (last 1000 "
                                   "samples)"},
    }
    (ta, da), (tb, db) = bracket(diags, DRIVER, t0, t1)
    (tc, ca), (td, cb) = bracket(diags, CONTROLLER, t0, t1)

    def delta(a: dict[str, str], b: dict[str, str], key: str) -> int:
        return int(b[key]) - int(a[key])

    missed = {
        "driver_missed_reads": delta(da, db, "missed_reads"),
        "driver_command_gaps": delta(da, db, "gaps"),
        "driver_watchdog_trips": delta(da, db, "watchdog_trips"),
        "driver_bus_errors": delta(da, db, "bus_errors"),
        "driver_rejected_commands": delta(da, db, "rejected"),
        "controller_missed_periods": delta(ca, cb, "missed_periods"),
        "counted_over_s": round(min(tb - ta, td - tc) * 1e-9, 2)}
    rates = {
        "driver_reads_hz": round(float(np.median([float(r["read_rate_hz"]) for r in driver])), 1),
        "driver_commands_applied_hz": round(delta(da, db, "commands") / ((tb - ta) * 1e-9), 1),
        "controller_hz": round(float(np.median([float(r["achieved_rate_hz"])
                                                for r in controller])), 1),
        "estimator_hz": round(float(np.median([float(r["rate_hz"]) for r in estimator])), 1)}
    return {"stages": stages, "missed": missed, "rates": rates}


def wire_time() -> dict[str, dict[str, float]]:
    """One cycle's wire time (us) at the baud rates of WIRE_BAUDRATES, return delay 0, from
    ``results/servo_bus_timing.json``."""
    rows = json.loads(WIRE_TIMING.read_text())
    out = {}
    for baud in WIRE_BAUDRATES:
        row = next(r for r in rows if r["baudrate"] == baud and r["return_delay_us"] == 0)
        out[str(baud)] = {k: row[k] for k in ("read_us", "write_us", "cycle_us")}
    return out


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
        from diagnostic_msgs.msg import DiagnosticArray  # type: ignore[import-untyped]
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
    from cdpr_msgs.msg import CableForces, EndEffectorState  # type: ignore[import-untyped]
    from sensor_msgs.msg import JointState  # type: ignore[import-untyped]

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


# ------------------------------------------------------------------------ report
def _ms(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _row(label: str, cells: list[str]) -> str:
    return f"| {label} | " + " | ".join(cells) + " |"


def markdown(result: dict[str, Any]) -> str:
    """The results as Markdown tables (``results/servo_round_trip.md``)."""
    runs = result["rates"]
    lines = [
        "Round trip through the emulated servo bus (`python -m bench.servo_round_trip`; "
        "the module docstring says how each line is measured). Times in ms.", "",
        _row("stage", [c for r in runs for c in (f"{r['rate_hz']:g} Hz p50", "p99")]),
        "|---" * (1 + 2 * len(runs)) + "|"]
    for key, label in result["stages"].items():
        lines.append(_row(label, [_ms(r["stages"][key][q]) for r in runs
                                  for q in ("p50_ms", "p99_ms")]))
    lines.append(_row("control period", [c for r in runs for c in (f"{r['period_ms']:.2f}", "")]))
    for baud, w in result["wire_time_us"].items():
        lines.append(_row(
            f"+ wire time of one cycle on a real bus at {int(baud) // 1_000_000} Mbps: read "
            f"{w['read_us']:g} us + write {w['write_us']:g} us (computed: "
            "results/servo_bus_timing.json; the emulator answers at once, so it is in no line "
            "above)", [c for _ in runs for c in (f"{w['cycle_us'] / 1e3:.2f}", "")]))
    lines += ["", _row("rates (Hz), missed (counts), CPU (cores)",
                       [f"{r['rate_hz']:g} Hz" for r in runs]), "|---" * (1 + len(runs)) + "|"]
    for group in ("rates_hz", "missed", "cpu_cores"):
        for key in runs[0][group]:
            lines.append(_row(f"{group}: {key}", [f"{r[group][key]:g}" for r in runs]))
    lines.append(_row("load average (1 min) before the graph started; at the window's start, "
                      "end", [f"{r['loadavg_before_graph'][0]:.2f}; {r['loadavg_start'][0]:.2f}, "
                              f"{r['loadavg_end'][0]:.2f}" for r in runs]))
    lines.append(_row("CPU cores of the machine",
                      [str(result["machine"]["cpu_count"])] * len(runs)))
    return "\n".join(lines) + "\n"


def summary_lines(result: dict[str, Any]) -> list[str]:
    out = []
    for r in result["rates"]:
        s = r["stages"]
        out.append(f"{r['rate_hz']:g} Hz: round trip p50 {_ms(s['round_trip']['p50_ms'])} ms, "
                   f"p99 {_ms(s['round_trip']['p99_ms'])} ms; bus read "
                   f"{_ms(s['bus_read']['p50_ms'])} ms, write {_ms(s['bus_write']['p50_ms'])} ms; "
                   f"commands {r['rates_hz']['driver_commands_applied_hz']:g} Hz; load "
                   f"{r['loadavg_start'][0]:.2f}")
    return out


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
    result = run(tuple(args.rates), args.duration, args.warmup, env, args.max_load)
    table = markdown(result)
    print(table, end="")
    for line in summary_lines(result):
        print(line)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
        out.with_suffix(".md").write_text(table)
        print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
