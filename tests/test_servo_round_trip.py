"""``results/servo_round_trip.*`` (``python -m bench.servo_round_trip``, also run by ``make
bench``): the file is there, in the shape the benchmark writes now, its table is the JSON's and
the README quotes it; and the benchmark's arithmetic on made-up timestamps. No timing is
asserted: the figures are this machine's, under its load, at the time of the run."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from bench import round_trip_figures as rtf
from bench import servo_round_trip as rt
from cdpr_ros.provenance import render

REPO = Path(__file__).resolve().parents[1]
RERUN = "stale: rerun .venv/bin/python -m bench.servo_round_trip"
NO_P50 = {"estimator_solve"}  # its diagnostics report p99 only
NO_P99 = {"command_to_bus"}  # a difference of medians


def results() -> dict[str, Any]:
    assert rt.RESULTS.is_file(), f"missing {rt.RESULTS}: run .venv/bin/python -m " \
                                 "bench.servo_round_trip"
    return json.loads(rt.RESULTS.read_text())


def ms_figures(result: dict[str, Any]) -> set[str]:
    """Every time in the results as the README writes it (ms, 2 decimals)."""
    out = {f"{w['cycle_us'] / 1e3:.2f}" for w in result["wire_time_us"].values()}
    for run in result["rates"]:
        out.add(f"{run['period_ms']:.2f}")
        for stage in [*run["stages"].values(), run["sample_to_command_published"]]:
            out |= {f"{stage[k]:.2f}" for k in ("p50_ms", "p99_ms", "max_ms", "p99_max_ms")
                    if stage.get(k) is not None}
    return out


def test_results_are_current_in_shape():
    result = results()
    assert result["stages"] == rt.STAGES, RERUN
    assert [r["rate_hz"] for r in result["rates"]] == list(rt.RATES_HZ), RERUN
    assert result["wire_time_us"] == rtf.wire_time(), "stale against servo_bus_timing.json"
    for run in result["rates"]:
        assert list(run["stages"]) == list(rt.STAGES), RERUN
        for key, stage in run["stages"].items():
            assert (stage["p50_ms"] is None) == (key in NO_P50), (run["rate_hz"], key)
            assert (stage["p99_ms"] is None) == (key in NO_P99), (run["rate_hz"], key)
        assert run["duration_s"] >= rt.DURATION_S - 0.5, "not a full run"
        assert all(len(run[k]) == 3 for k in ("loadavg_before_graph", "loadavg_start",
                                              "loadavg_end"))
        assert {"driver_reads_hz", "driver_commands_applied_hz", "controller_hz",
                "commands_hz"} <= run["rates_hz"].keys(), RERUN
        assert {"driver_missed_reads", "controller_missed_periods", "driver_watchdog_trips",
                "driver_bus_errors"} <= run["missed"].keys(), RERUN
        assert {*rt.NODES, "emulator", "other work on the machine"} <= run["cpu_cores"].keys()
        assert all(code == 0 for code in run["exit_codes"].values()), run["exit_codes"]
    table = rt.RESULTS.with_suffix(".md").read_text()
    assert table == render(rtf.markdown, result), \
        f"{rt.RESULTS.with_suffix('.md')} is not the JSON's"


def test_readme_quotes_the_results():
    result = results()
    readme = (REPO / "docs" / "contract.md").read_text()
    section = readme.split("### The hardware side", 1)[1].split("\n### ", 1)[0]
    paragraph = next(p for p in section.split("\n\n") if "results/servo_round_trip" in p)
    quoted = re.findall(r"(\d+\.\d+) ms", paragraph)
    assert len(quoted) >= 6 and set(quoted) <= ms_figures(result), \
        set(quoted) - ms_figures(result)
    runs = result["rates"]
    for pattern, produced in (
            (r"load average (\d+\.\d+)", {f"{x:.2f}" for r in runs for key in (
                "loadavg_before_graph", "loadavg_start", "loadavg_end") for x in r[key]}),
            (r"(\d+\.\d+) cores", {f"{x:.2f}" for r in runs for x in r["cpu_cores"].values()}),
            (r"(\d+(?:\.\d+)?) Hz", {f"{x:g}" for r in runs for x in (
                r["rate_hz"], *r["rates_hz"].values())}),
            (r"(\d+) times", {f"{x:g}" for r in runs for x in r["missed"].values()})):
        found = set(re.findall(pattern, paragraph))
        assert found and found <= produced, (pattern, found - produced)


def test_stages_from_timestamps():
    """Each stage is the difference of the right timestamps, matched by stamp, within the
    window; a state without a command is counted, not matched with another."""
    ms = 1_000_000
    t0, t1 = 1_000 * ms, 1_100 * ms
    stamps = [t0 - 10 * ms, *range(t0, t1, 10 * ms), t1]  # one before, ten in, one after
    js = [(s, s + 1 * ms, s + 1 * ms + 200_000) for s in stamps]
    ees = [(s, s + 3 * ms, s + 3 * ms + 200_000) for s in stamps]
    cmd = [(s, s + 6 * ms, s + 6 * ms + 200_000) for s in stamps if s != t0 + 50 * ms]
    figures = rtf.stream_figures(js, ees, cmd, t0, t1)
    stages = figures["stages"]
    for key, expected in (("sample_to_cable_states", 1.0), ("cable_states_to_state", 2.0),
                          ("state_to_command", 3.0), ("sample_to_command_published", 6.0),
                          ("dds_hop", 0.2), ("sample_to_command_at_observer", 6.2)):
        assert stages[key]["p50_ms"] == stages[key]["p99_ms"] == expected, key
    assert stages["state_to_command"]["n"] == 9 and stages["dds_hop"]["n"] == 29
    assert figures["states_without_command"] == 1
    assert figures["rates"] == {"cable_states_hz": 100.0, "state_hz": 100.0,
                                "commands_hz": 90.0}


def test_window_percentiles_leave_out_empty_windows():
    reports = [{"write_p50_ms": "0.200", "write_p99_ms": "0.900"},
               {"write_p50_ms": "0.000", "write_p99_ms": "0.000"},  # nothing written
               {"write_p50_ms": "0.300", "write_p99_ms": "1.500"},
               {"write_p50_ms": "0.250", "write_p99_ms": "1.100"}]
    figures = rtf.window_percentiles(reports, "write")
    assert (figures["p50_ms"], figures["p99_ms"], figures["p99_max_ms"]) == (0.25, 1.1, 1.5)
    assert figures["reports"] == 3


def test_header_stamp_from_the_serialised_bytes():
    from builtin_interfaces.msg import Time
    from cdpr_msgs.msg import CableForces, EndEffectorState
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    for msg_type in (JointState, EndEffectorState, CableForces):
        msg = msg_type()
        msg.header.stamp = Time(sec=1_754_000_123, nanosec=456_789_012)
        msg.header.frame_id = "world"
        assert rtf.header_stamp_ns(serialize_message(msg)) == 1_754_000_123_456_789_012
