"""The figures of ``bench.servo_round_trip`` (its module docstring says how each is measured)
from what its observer took: the stages between the nodes from the DDS timestamps, the nodes'
own figures from their ``/diagnostics``, the computed wire time; and their report, the
Markdown of ``results/servo_round_trip.md`` and the summary lines."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WIRE_TIMING = ROOT / "results" / "servo_bus_timing.json"
WIRE_BAUDRATES = (1_000_000, 4_000_000)
DIAG_WINDOW_S = 2.0  # the driver's and controller's loop statistics cover this much
DRIVER, ESTIMATOR, CONTROLLER = "cdpr/servo_driver", "cdpr/state_estimator", "cdpr/pid_controller"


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
    rows = json.loads(WIRE_TIMING.read_text())["rows"]
    out = {}
    for baud in WIRE_BAUDRATES:
        row = next(r for r in rows if r["baudrate"] == baud and r["return_delay_us"] == 0)
        out[str(baud)] = {k: row[k] for k in ("read_us", "write_us", "cycle_us")}
    return out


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
    """One line per rate: round trip, bus read and write, commands applied, load."""
    out = []
    for r in result["rates"]:
        s = r["stages"]
        out.append(f"{r['rate_hz']:g} Hz: round trip p50 {_ms(s['round_trip']['p50_ms'])} ms, "
                   f"p99 {_ms(s['round_trip']['p99_ms'])} ms; bus read "
                   f"{_ms(s['bus_read']['p50_ms'])} ms, write {_ms(s['bus_write']['p50_ms'])} ms; "
                   f"commands {r['rates_hz']['driver_commands_applied_hz']:g} Hz; load "
                   f"{r['loadavg_start'][0]:.2f}")
    return out
