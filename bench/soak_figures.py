"""The figures of ``bench.soak`` (its module docstring says how each is counted) from the
sim's and controller's ``/diagnostics`` and the recorded bag: each stream's rate and gaps, the
tracking error; and their report, the summary lines that ``python -m bench.soak`` prints and
``results/reliability.md`` quotes (``tools/reliability_report.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

LATE = 1.5  # an interval longer than this many nominal periods is a gap


# ------------------------------------------------------------------------ diagnostics
def latest_status(diags: list[tuple[float, Any]], name: str,
                  before: float = float("inf")) -> tuple[float, dict[str, str]] | None:
    """(receive time, values) of the newest status ``name`` received before ``before``."""
    for t, msg in reversed(list(diags)):
        if t >= before:
            continue
        for status in msg.status:
            if status.name == name:
                return t, {kv.key: kv.value for kv in status.values}
    return None


def counter(values: dict[str, str] | None, key: str) -> int:
    """The integer ``key`` of a status's values (a clear error if it is not there)."""
    if values is None or key not in values:
        raise RuntimeError(f"no {key!r} in the diagnostics {values}")
    return int(values[key])


# ------------------------------------------------------------------------ the bag
def read_bag(path: Path) -> tuple[dict[str, list[Any]], dict[str, np.ndarray]]:
    """Every message of the soak's topics (``bench.soak.TOPICS``) in the bag, deserialised,
    and the recorder's receive times (ns), per topic in storage order."""
    from cdpr_msgs.msg import (
        CableForces,
        EndEffectorState,
        TrajectorySetpoint,
    )
    from rclpy.serialization import deserialize_message

    from cdpr_ros.bags import BagReader

    types = {"/cdpr/state": EndEffectorState, "/cdpr/cable_forces": CableForces,
             "/cdpr/setpoint": TrajectorySetpoint}
    out: dict[str, list[Any]] = {t: [] for t in types}
    received: dict[str, list[int]] = {t: [] for t in types}
    with BagReader(path) as bag:
        for conn, stamp, raw in bag.messages():
            if conn.topic in types:
                out[conn.topic].append(deserialize_message(raw, types[conn.topic]))
                received[conn.topic].append(stamp)
    return out, {t: np.array(v, dtype=np.int64) for t, v in received.items()}


def stamps_ns(msgs: list[Any]) -> np.ndarray:
    from cdpr_ros.ros.conversions import stamp_to_ns

    return np.array([stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)


def stream_figures(stamps: np.ndarray, t0: int, t1: int, rate: float) -> dict[str, Any]:
    """Rate and gaps of one stream over the stamp window [t0, t1) (ns)."""
    inside = np.sort(stamps[(stamps >= t0) & (stamps < t1)])
    span = (t1 - t0) * 1e-9
    achieved = len(inside) / span
    intervals = np.diff(inside) * 1e-9
    period = 1.0 / rate
    late = intervals[intervals > LATE * period]
    return {"messages": int(len(inside)), "achieved_hz": achieved, "nominal_hz": rate,
            "fraction": achieved / rate, "gaps": int(len(late)),
            "missing_periods_in_gaps": int(np.sum(np.round(late / period) - 1)),
            "interval_p99_ms": float(np.percentile(intervals, 99) * 1e3) if len(intervals)
            else None,
            "interval_max_ms": float(intervals.max() * 1e3) if len(intervals) else None}


def tracking(states: list[Any], setpoints: list[Any], t0: int, t1: int) -> dict[str, float]:
    """RMS and max distance (m) of the states stamped in [t0, t1) from the reference at their
    stamps."""
    from cdpr_ros.reference.setpoints import StampedSetpoint
    from cdpr_ros.ros.conversions import xyz

    sp_stamps = stamps_ns(setpoints)
    order = np.argsort(sp_stamps, kind="stable")
    sp_stamps = sp_stamps[order]
    sps = [setpoints[i] for i in order]
    errors = []
    for msg, stamp in zip(states, stamps_ns(states), strict=True):
        if not t0 <= stamp < t1:
            continue
        i = int(np.searchsorted(sp_stamps, stamp, side="right")) - 1
        if i < 0:
            continue
        sp = sps[i]
        ref = StampedSetpoint(int(sp_stamps[i]), xyz(sp.position), xyz(sp.velocity),
                              xyz(sp.acceleration), bool(sp.final)).at(int(stamp))
        errors.append(float(np.linalg.norm(xyz(msg.position) - ref.position)))
    if not errors:
        return {"rms_m": float("nan"), "max_m": float("nan"), "states": 0}
    err = np.array(errors)
    return {"rms_m": float(np.sqrt(np.mean(err**2))), "max_m": float(err.max()),
            "states": len(errors)}


# ------------------------------------------------------------------------ report
def summary_lines(r: dict[str, Any]) -> list[str]:
    """The soak's figures and targets of ``r`` (a soak.json), one line each."""
    c, s, k, tr = r["commands"], r["state_stream"], r["command_stream"], r["tracking"]
    lines = [
        f"duration {r['duration_s']:.0f} s at {r['nominal_rate_hz']:g} Hz, "
        f"{r['machine']['cpu_count']} CPUs, busy {r['machine']['busy_fraction']:.0%} (this "
        f"graph {sum(r['cpu_cores'].values()):.2f} cores, other work "
        f"{r['machine']['other_cores']:.2f})",
        "thread_priority (SCHED_FIFO): " + (
            ", ".join(f"{n} {p}" for n, p in prio.items()) if isinstance(
                prio := r["graph"].get("thread_priority", "not set"), dict) else str(prio)),
        f"commands over the window: sent {c['sent']}, applied {c['applied']}, lost "
        f"{c['lost']}, duplicated {c['duplicated']}, uncounted {c['uncounted']}, rejected "
        f"{c['rejected']}"
        + "".join(f", {k} {v}" for k, v in c["rejected_by_reason"].items() if v)
        + "; whole run: "
        f"controller sent {c['sent_whole_run_by_controller']}, recorded "
        f"{c['recorded_whole_run']}",
        f"state rate {s['achieved_hz']:.2f} Hz ({s['fraction']:.2%}), gaps {s['gaps']}, "
        f"interval max {s['interval_max_ms']:.1f} ms",
        f"command rate {k['achieved_hz']:.2f} Hz ({k['fraction']:.2%}), gaps {k['gaps']}, "
        f"interval max {k['interval_max_ms']:.1f} ms",
        f"sim over the window: gaps {r['sim_window']['gaps']}, watchdog trips "
        f"{r['sim_window']['watchdog_trips']}",
        f"tracking RMS {tr['rms_m'] * 1e3:.2f} mm, max {tr['max_m'] * 1e3:.2f} mm",
        "RSS growth: " + ", ".join(f"{n} {v['start_mb']:.1f}->{v['end_mb']:.1f} MB "
                                   f"({v['growth']:+.1%})" for n, v in r["rss"].items()),
        "CPU (cores): " + ", ".join(f"{n} {v:.2f}" for n, v in r["cpu_cores"].items()),
    ]
    for name, t in r["targets"].items():
        value = "n/a" if t["value"] is None else f"{t['value']:.4g}"
        lines.append(f"target {name}: {value} {'PASS' if t['pass'] else 'FAIL'}")
    return lines
