"""Write results/reliability.md from the JSON the reliability tests write (issue #23).

    CDPR_FIGURES_OUT=results/reliability.json .venv/bin/python -m pytest -s <TEST_FILES>
    .venv/bin/python -m tools.reliability_report

Every figure of the text is a figure a test recorded (``tests/_figures.py``) in
results/reliability.json, named by its test; every pass count is the outcomes that run recorded.
The soak section and the paragraph after it come from results/soak.json and
results/soak_normal_scheduler.json (``python -m bench.soak`` rewrites the page after a soak).
A figure or key the text needs and the JSON lacks is an error naming it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script: bench/ beside tools/
    sys.path.insert(0, str(ROOT))

from bench.soak_figures import summary_lines  # noqa: E402

RESULTS = ROOT / "results"
FIGURES = RESULTS / "reliability.json"
SOAK = RESULTS / "soak.json"
NORMAL = RESULTS / "soak_normal_scheduler.json"
REPORT = RESULTS / "reliability.md"
TEST_FILES = ("tests/test_safety_graph.py", "tests/test_sim_restart.py",
              "tests/test_failover_graph.py", "tests/test_shutdown.py",
              "tests/test_policy_files.py", "tests/test_config_errors.py", "tests/test_safety.py",
              "tests/test_trajectories.py", "tests/test_arbiter.py", "tests/test_soak.py")
SG = "tests/test_safety_graph.py::"
KILL = SG + "test_watchdog_floods_and_estop_with_a_real_controller"
STAMPS = SG + "test_bad_stamps_are_rejected_and_counted_and_the_floor_holds"
LOCKSTEP = SG + "test_lockstep_wrong_stamps_are_not_accepted_commands"
RESTART = ("tests/test_sim_restart.py::"
           "test_controllers_stay_alive_and_idle_without_a_sim_and_pick_up_a_new_one")
FAILOVER = "tests/test_failover_graph.py::test_failover_to_the_fallback_then_to_nothing"
EXIT = "tests/test_shutdown.py::test_every_node_exits_within_the_bound"
STUCK = "tests/test_shutdown.py::test_a_stuck_shutdown_exits_hard_with_one_line"
SOAK_TEST = "tests/test_soak.py::test_soak_20s_loses_no_command_and_keeps_memory"


class ReportError(KeyError):
    """A figure, test or key the report needs is not in its JSON."""

    def __str__(self) -> str:
        return str(self.args[0])


class Figures:
    """The figures and outcomes of results/reliability.json."""

    def __init__(self, data: dict[str, Any], where: str = "results/reliability.json") -> None:
        self.where = where
        try:
            self.tests: dict[str, dict[str, Any]] = data["tests"]
            self.figures = {(f["test"], f["name"]): f for f in data["figures"]}
        except (KeyError, TypeError) as exc:
            raise ReportError(f"{where}: no {exc} (not written by tests/_figures.py?)") from exc

    def value(self, test: str, name: str) -> Any:
        if (test, name) not in self.figures:
            raise ReportError(f"{self.where}: no figure {name!r} of {test}")
        return self.figures[test, name]["value"]

    def __call__(self, test: str, name: str, fmt: str = ".3f", scale: float = 1.0) -> str:
        value = self.value(test, name)
        if not isinstance(value, (int, float)):
            return str(value)
        return f"{value if scale == 1.0 else value * scale:{fmt}}"

    def over(self, prefix: str, name: str) -> list[Any]:
        """``name`` of every test whose id starts with ``prefix`` (parametrized tests)."""
        found = [f["value"] for (t, n), f in self.figures.items() if t.startswith(prefix)
                 and n == name]
        if not found:
            raise ReportError(f"{self.where}: no figure {name!r} of {prefix}*")
        return found

    def outcome(self, test: str) -> str:
        if test not in self.tests:
            raise ReportError(f"{self.where}: no outcome of {test} (not run?)")
        return str(self.tests[test]["outcome"])

    def tally(self, prefix: str) -> str:
        """``12 of 12 passed`` over the tests whose id starts with ``prefix``, naming failures."""
        ran = {t: r["outcome"] for t, r in self.tests.items() if t.startswith(prefix)}
        if not ran:
            raise ReportError(f"{self.where}: no outcome of {prefix}* (not run?)")
        passed = sum(o == "passed" for o in ran.values())
        failed = [t.split("::", 1)[1] for t, o in ran.items() if o != "passed"]
        return f"{passed} of {len(ran)} passed" + (
            f"; not passed: {', '.join(f'`::{t}`' for t in failed)}" if failed else "")

    def runs(self) -> list[tuple[str, str, str]]:
        """(date, code version, command) of the runs behind the figures, oldest first."""
        return sorted({(r["date"], r["code_version"], r["command"]) for r in self.tests.values()})


def soak_section(r: dict[str, Any]) -> list[str]:
    """The soak's figures from its JSON (``bench.soak_figures.summary_lines``)."""
    missed = [n for n, t in r["targets"].items() if not t["pass"]]
    overall = "targets missed: " + ", ".join(missed) + "." if missed else "every target met."
    return (["## Soak", "", f"`make soak` (`{r['command']}`); figures from `results/soak.json`:",
             ""] + [f"- {line}" for line in summary_lines(r)] + ["", f"Overall: {overall}", ""])


def render(figures: dict[str, Any], soak: dict[str, Any], normal: dict[str, Any]) -> str:
    """results/reliability.md from reliability.json, soak.json and soak_normal_scheduler.json."""
    f = Figures(figures)
    pct = lambda x: f"{100 * x:.2f} %"  # noqa: E731
    runs = "; ".join(f"`{cmd}` on {date} (code {code})" for date, code, cmd in f.runs())
    exits = f.over(EXIT, "slowest_exit")
    growth = [v["growth"] for r in (soak, normal) for v in r["rss"].values()]
    lost = [r["commands"]["lost"] for r in (soak, normal)]
    lines = [
        "# Reliability: the failure cases of issue #11", "",
        "One section per case of issue #11: what was done (the test, `file::name`) and what "
        "happened. Every case is a test with real node processes over real DDS (isolated "
        "domain) unless it says \"core\". Written by `python -m tools.reliability_report` from "
        "`results/reliability.json`, which the tests write when asked (`CDPR_FIGURES_OUT`, "
        "`tests/_figures.py`): each figure is one a test recorded, with its test named in the "
        "section, and each pass count is that run's outcomes. The figures come from: "
        f"{runs}, on this 2-core machine with other work beside it. The soak section comes from "
        "`results/soak.json` (`make soak`).", "",
        "Rerun the tests it describes, then this page:", "",
        "    CDPR_FIGURES_OUT=results/reliability.json .venv/bin/python -m pytest -s \\",
        *(f"        {' '.join(TEST_FILES[i:i + 3])} \\" for i in range(0, len(TEST_FILES) - 3, 3)),
        f"        {' '.join(TEST_FILES[9:])}",
        "    .venv/bin/python -m tools.reliability_report", "",
        "## kill -9 of the active controller", "",
        f"`{KILL}` ({f.outcome(KILL)}; sim_node, pid_controller at 10 Hz, trajectory_publisher "
        "on the circle): the PID is killed mid-circle (moving > 0.05 m/s). The sim held "
        f"(brakes: velocity 0, the position frozen to the bit over the next 0.5 s, "
        f"{f(KILL, 'held_states_frozen', 'd')} states) {f(KILL, 'hold_after_last_command')} s "
        "after the last command's stamp (asserted: <= "
        f"{f.figures[KILL, 'hold_after_last_command']['bound'].removeprefix('<= ')} s, 3 "
        "periods + 0.05 s; the watchdog is 2.5 periods), `/diagnostics` ERROR with `watchdog: "
        "holding`. The PID restarted: tracking within 20 mm again "
        f"{f(KILL, 'tracking_again_after_restart', '.1f')} s after its start (its process "
        "start-up included), then OK.", "",
        "## kill -9 of the sim", "",
        f"`{RESTART}` ({f.outcome(RESTART)}; sim_node, trajectory_publisher, pid_controller and "
        "a policy_controller running `ppo_track`, both behind a command_arbiter): the sim is "
        "killed and stays dead for 3 s. Every controller process and the arbiter kept running; "
        "from 0.3 s after the kill "
        f"{f(RESTART, 'commands_during_outage', 'd')} messages were published on "
        "`cdpr/cable_forces`, `cdpr/pid/cable_forces` and `cdpr/ppo_track/cable_forces` "
        "together (a command is computed only from a new state), and the arbiter reported "
        "ERROR \"nothing forwarded: 'pid' silent for ...\". A new sim_node was picked up with "
        "nothing else restarted: commands resumed on all three topics, the arbiter forwarded "
        "`pid` again and went OK, and the end effector tracked the circle within 10 mm (max "
        f"over 1 s; asserted) {f(RESTART, 'tracking_after_first_state', '.1f')} s after the new "
        "sim's first state; over the next 2 s the max error was "
        f"{f(RESTART, 'error_max_after_restart', '.2f')} mm (before the kill "
        f"{f(RESTART, 'error_max_before_kill', '.2f')} mm).", "",
        "## Arbiter failover", "",
        f"`{FAILOVER}` ({f.outcome(FAILOVER)}; sim_node, trajectory_publisher, two PIDs `pid` "
        "and `pid_b`, command_arbiter with `fallback_controllers: [pid_b]`, `max_command_age` "
        "0.5 s): a switch to `pid_b` sent within 0.1 s of its kill is refused or undone, `pid` "
        "drives throughout. kill -9 of the active `pid`: `pid_b`'s commands were forwarded "
        f"{f(FAILOVER, 'failover_after_kill')} s after the kill by the arbiter's clock "
        f"(asserted: {f.figures[FAILOVER, 'failover_after_kill']['bound']} s, "
        "`max_command_age` + one check period + slack), `active_controller` reads `pid_b`, WARN "
        "\"failed over to 'pid_b'\"; tracking error max "
        f"{f(FAILOVER, 'error_max_before_failover', '.1f')} mm before, "
        f"{f(FAILOVER, 'error_max_after_failover', '.1f')} mm after. kill -9 of `pid_b` too: "
        f"ERROR {f(FAILOVER, 'error_after_fallback_killed')} s later, "
        f"\"{f(FAILOVER, 'error_message')}\", nothing forwarded from then on, "
        "`cdpr/active_controller` is `\"\"`; a switch to the dead `pid` is refused with the "
        f"reason. The rules themselves: `tests/test_arbiter.py` (core, "
        f"{f.tally('tests/test_arbiter.py::')}).", "",
        "## Floods", "",
        "Same test as the controller kill, its second part: a flood of `[-1]*4` for 3 s, then "
        "of NaN for 3 s, paced at up to 5 kHz from another process beside the real PID. It ran "
        f"at {f(KILL, 'flood_rate_out_of_range', '.0f')} and {f(KILL, 'flood_rate_nan', '.0f')} "
        f"Hz; the state stream held {f(KILL, 'flood_state_rate', '.1f')} Hz of its 100 Hz, the "
        f"PID's commands were applied in {f(KILL, 'flood_pid_applied_share', '.0%')} of its "
        f"periods, the watchdog held {f(KILL, 'flood_watchdog_holds', 'd')} time(s), and "
        f"{f(KILL, 'flood_rejected_out_of_range', 'd')} out-of-range and "
        f"{f(KILL, 'flood_rejected_nan', 'd')} NaN commands were rejected and counted by "
        "reason (none applied); the end effector stayed above the floor. The test asserts each "
        "of these; its comments give the bounds and the measurements behind them.", "",
        "Before the fix (issue #11) this part failed on the state rate: each flood message "
        "costs the sim CPU, and under rclpy's EventsExecutor the state timer's events queued "
        "behind the backlog of command events. The fix (`sim_node`: the robot boundary calls "
        "the state tick before each command when it is a period late, and the timer skips a "
        "tick that was just served) keeps the state rate above; the PID's share depends on the "
        "CPU left to it, a process sharing the two cores with the flood.", "",
        "## Stale, future and old stamps", "",
        f"`{STAMPS}` ({f.outcome(STAMPS)}): commands stamped 0, 1 h old, 1 h ahead, 1 s old and "
        "1 s ahead are all rejected, counted (`rejected_stale` "
        f"{f(STAMPS, 'rejected_stale', 'd')}, `rejected_future` "
        f"{f(STAMPS, 'rejected_future', 'd')}, `commands` {f(STAMPS, 'commands', 'd')}) and the "
        "end effector stays braked; one valid command releases it, one stamped 0.2 s before it "
        f"is rejected as `older_than_last` ({f(STAMPS, 'rejected_older_than_last', 'd')}). "
        f"`::{LOCKSTEP.split('::')[1]}` ({f.outcome(LOCKSTEP)}): in lockstep, 20 commands for "
        "stamps other than the waited-for step are counted as `rejected_wrong_stamp` "
        f"{f(LOCKSTEP, 'rejected_wrong_stamp', 'd')}, `commands` 0 (the issue's probe counted "
        "them as 20 commands). The acceptance rules (wrong length, non-finite, out of range "
        "beyond `clip_tolerance`, age and future limits, order, rate limit): "
        f"`tests/test_safety.py` (core, {f.tally('tests/test_safety.py::')}).", "",
        "## Out-of-workspace trajectory and the floor", "",
        "`tests/test_config_errors.py::test_a_reference_leaving_the_workspace_is_refused_at_"
        "start_up`: `goal=[0,0,-2]` (point and hold), `centre=[5,5,5] radius=1.9`, and a "
        "waypoint circle whose centre is inside but rim is not: the node exits 1 with one error "
        "line naming the parameters and the workspace bounds. "
        "`::test_a_reference_leaving_the_workspace_is_refused_at_run_time`: the same values "
        "through `set_parameters` are refused with the reason and the parameters stay as they "
        "were. Core: `tests/test_trajectories.py` "
        f"({f.tally('tests/test_trajectories.py::')}), among them "
        "`::test_every_point_of_the_path_is_checked_not_only_the_centre`, "
        "`::test_the_issues_references_are_refused`, "
        "`::test_waypoint_lists_are_checked_at_every_waypoint` and "
        "`::test_point_to_point_back_into_the_workspace_is_allowed`. The floor (the issue's "
        "free fall to z = -588 m): in `::test_bad_stamps_are_rejected_and_counted_and_the_"
        "floor_holds`, 2 s of 0.01 N commands (valid, in range) let the end effector fall; it "
        "stops at the floor margin (workspace low z - 0.1 m; "
        f"{f(STAMPS, 'floor_stop_off_margin', '.1e')} m off it), holds with velocity 0 and "
        "`workspace: fault`, ERROR, until `~/reset`.", "",
        "## Malicious and corrupt policy files", "",
        "`tests/test_policy_files.py` "
        f"({f.tally('tests/test_policy_files.py::')}): an SB3 zip whose pickle would create a "
        "file, listed with its sha256 in a `manifest.json` beside it, is refused at start-up by "
        "path (`::test_malicious_zip_by_path_at_start_up_is_refused`: exit != 0, \"SB3 zip "
        "unpickles code\", the file not created) and through a runtime `set_parameters` from a "
        "peer (`::test_runtime_policy_changes_refuse_bad_files_and_switch_good_ones`), as are "
        "an unlisted copy (\"is not listed in\") and a corrupt export whose sha256 matches the "
        "trusted manifest (\"cannot read weights\"); after each refusal `policy` still reads "
        "`trpo` and the node runs it; then a switch to `ppo` works. Core: corrupt exports with "
        "matching sha256 (bytes flipped, truncated, a pickled object array in the `.npz`, a "
        "wrong shape, a wrong spec) are refused with the reason and nothing is unpickled "
        "(`::test_corrupt_export_with_matching_sha_is_refused`), a neighbouring manifest does "
        "not make a file trusted, a changed file is refused by sha256, the node runs with torch "
        "and SB3 unimportable.", "",
        "## Config errors", "",
        "`tests/test_config_errors.py` "
        f"({f.tally('tests/test_config_errors.py::')}): "
        "`::test_a_robot_yaml_without_tension_max_is_refused_naming_the_file` (sim_node, "
        "pid_controller, trajectory_publisher): exit 1, one error line naming the file and "
        "`'tension_max'` (it used to start with 15 N). "
        "`::test_a_wrong_type_in_a_params_file_names_the_file_and_parameter`: exit 1, one error "
        "line naming the params file and the parameter.", "",
        "## Shutdown bound", "",
        f"`{EXIT}` (every node: sim_node, pid_controller, policy_controller, "
        "trajectory_publisher, command_arbiter, bag_recorder, bag_player): after SIGINT, after "
        "SIGTERM, and after half of them were `kill -9`'ed (either half), every remaining "
        f"process was gone within {max(exits):.2f} s at the slowest of {len(exits)} runs "
        f"(asserted: {f.figures[next(k for k in f.figures if k[0].startswith(EXIT))]['bound']} "
        "s, the 5 s `SHUTDOWN_GRACE_S` plus margin) and the recorder's bag was complete. "
        f"`::{STUCK.split('::')[1]}`: a teardown blocked in C, a hanging `close` and one holding "
        "the GIL exit with status 1 and one line, after "
        + ", ".join(f"{t:.2f} s" for t in f.over(STUCK, "exit_after_start"))
        + " (process start-up included). `tests/test_shutdown.py`: "
        f"{f.tally('tests/test_shutdown.py::')}.", "",
        "## The soak, 20 s", "",
        f"`{SOAK_TEST}` ({f.outcome(SOAK_TEST)}; the soak's graph as in `make soak`, 20 s): "
        f"{f(SOAK_TEST, 'commands_sent', 'd')} commands, lost "
        f"{f(SOAK_TEST, 'commands_lost', 'd')}, duplicated "
        f"{f(SOAK_TEST, 'commands_duplicated', 'd')}; states at "
        f"{f(SOAK_TEST, 'state_rate_share', '.1%')} and commands at "
        f"{f(SOAK_TEST, 'command_rate_share', '.1%')} of 500 Hz, memory growth at most "
        f"{f(SOAK_TEST, 'rss_growth_max', '.1%')}.", "",
        *soak_section(soak),
        "How the rates are met: every node of the soak runs at its `thread_priority` "
        "(SCHED_FIFO, the list above; `cdpr_ros/realtime.py`, as ros2_control runs its control "
        "loop), and the controller computes at its tick on a state not yet used that arrived at "
        "most 1 ms before (`cdpr_ros/control/tick_trigger.py`). The run above had "
        f"{soak['machine']['other_cores']:.2f} cores of other work beside it (busy "
        f"{soak['machine']['busy_fraction']:.0%}): state and command intervals p99 "
        f"{soak['state_stream']['interval_p99_ms']:.2f} and "
        f"{soak['command_stream']['interval_p99_ms']:.2f} ms, "
        f"{soak['command_stream']['missing_periods_in_gaps']} missed controller periods in "
        f"{soak['duration_s']:.0f} s. The same graph on the normal scheduler "
        f"(`{normal['command']}`, `results/soak_normal_scheduler.json`: "
        f"{normal['machine']['other_cores']:.2f} cores of other work, busy "
        f"{normal['machine']['busy_fraction']:.0%}, {normal['duration_s']:.0f} s) kept "
        f"{pct(normal['state_stream']['fraction'])} of the states and "
        f"{pct(normal['command_stream']['fraction'])} of the commands, with "
        f"{normal['sim_window']['watchdog_trips']} watchdog holds and a tracking RMS of "
        f"{normal['tracking']['rms_m'] * 1e3:.2f} mm: on a shared 2-core machine a normal "
        "process is now and then kept off the CPU for longer than a period. "
        f"Lost commands in the two runs: {' and '.join(map(str, lost))}; no node's memory grew "
        f"by more than {max(growth):.1%}.",
    ]
    return "\n".join(lines) + "\n"


def load(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ReportError(f"{path}: missing (see {Path(__file__).name}'s docstring)")
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def write(report: Path = REPORT, figures: Path = FIGURES, soak: Path = SOAK,
          normal: Path = NORMAL) -> Path:
    report.write_text(render(load(figures), load(soak), load(normal)))
    return report


def main() -> int:
    try:
        path = write()
    except ReportError as exc:
        print(f"reliability_report: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
