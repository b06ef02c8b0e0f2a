"""``cdpr-eval``: tune PID gains and evaluate controllers in both protocols.

    cdpr-eval tune --dt 0.1 0.05                      # writes config/pid_gains.yaml
    cdpr-eval table --controllers pid trpo --protocol both --out results/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cdpr_ros.control.base import Controller
from cdpr_ros.control.pid import PIDController, load_gains
from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
from cdpr_ros.evaluation.reporting import plot_runs, write_table
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.paths import config_dir
from cdpr_ros.reference.trajectories import DEFAULT_PERIODS, make_timed, waypoints
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.rl.task import TaskConfig

PAPER_TRAJECTORIES = ("circle", "spiral1", "spiral2")


def make_controller(name: str, robot: RobotDescription, dt: float,
                    gains: Path | None = None) -> Controller:
    """``pid`` (tuned gains for ``dt``) or a policy name / zip path from the manifest."""
    if name == "pid":
        return PIDController(robot, load_gains(gains, dt))
    from cdpr_ros.control.policy import PolicyController

    return PolicyController.from_name(robot, name)


def evaluate(controllers: list[str], trajectories: list[str], protocol: str, dt: float,
             mode: str, robot: RobotDescription, gains: Path | None = None,
             points: int | None = None, budget_s: float | None = None,
             periods: dict[str, float] | None = None,
             realism: Realism | None = None) -> tuple[dict, list[dict]]:
    """Run every controller on every trajectory; returns the table and the raw runs.

    ``budget_s`` is the waypoint protocol's time per waypoint in seconds (default 32 steps),
    so a sweep over ``dt`` keeps the same time budget.
    """
    rows: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    steps = 32 if budget_s is None else max(1, int(round(budget_s / dt)))
    config = TaskConfig(dt=dt, mode=mode, max_steps=steps, realism=realism or Realism())
    for traj in trajectories:
        for name in controllers:
            ctrl = make_controller(name, robot, dt, gains)
            if protocol == "waypoint":
                pts = waypoints(traj, points if traj != "circle" else None)
                res = run_waypoints(ctrl, robot, pts, config)
                row = {"controller": name, "trajectory": traj, **res.summary()}
                runs.append({"label": name, "trajectory": traj, "reference": pts,
                             "actual": res.positions, "times": res.times,
                             "errors": res.errors})
            else:
                period = (periods or DEFAULT_PERIODS)[traj]
                timed = make_timed(traj, period=period)
                res = run_timed(ctrl, robot, timed, dt, mode, realism=realism)
                row = {"controller": name, "trajectory": traj, "period_s": period,
                       **res.summary()}
                runs.append({"label": name, "trajectory": traj, "reference": res.references,
                             "actual": res.positions, "times": res.times,
                             "errors": res.errors})
            rows.append(row)
    table = {"protocol": protocol, "dt": dt, "mode": mode,
             "steps_per_waypoint": steps if protocol == "waypoint" else None, "rows": rows}
    return table, runs


def _cmd_tune(args: argparse.Namespace) -> int:
    from cdpr_ros.evaluation.tuning import save_gains, tune_pid

    robot = load_robot(args.robot)
    out = args.out or config_dir() / "pid_gains.yaml"
    table = {}
    for dt in args.dt:
        gains, cost = tune_pid(robot, dt, args.mode, max_evals=args.evals)
        print(f"dt={dt:g} s: kp={gains.kp:.3f} ki={gains.ki:.3f} kd={gains.kd:.3f} "
              f"(tuning cost {cost:.5f} m)")
        table[dt] = (gains, cost)
    save_gains(out, table, args.mode)
    print(f"wrote {out}")
    return 0


def _cmd_table(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    protocols = ["waypoint", "timed"] if args.protocol == "both" else [args.protocol]
    for protocol in protocols:
        table, runs = evaluate(args.controllers, args.trajectories, protocol, args.dt,
                               args.mode, robot, args.gains, args.points)
        stem = args.out / f"{protocol}_table"
        columns = [("controller", "controller"), ("trajectory", "trajectory"),
                   ("rms_m", "RMS (m)"), ("max_m", "max (m)"), ("sim_time_s", "sim time (s)"),
                   ("saturation_share", "saturated share")]
        if protocol == "timed":
            columns.insert(2, ("period_s", "period (s)"))
            columns.insert(6, ("time_to_complete_s", "complete at (s)"))
        write_table(stem, table, columns,
                    f"{protocol} protocol, dt = {args.dt:g} s, {args.mode} physics")
        print(stem.with_suffix(".md").read_text())
        if not args.no_plots:
            for traj in args.trajectories:
                plot_runs(args.out / f"{protocol}_{traj}.png",
                          [r for r in runs if r["trajectory"] == traj],
                          f"{traj}, {protocol} protocol, dt = {args.dt:g} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cdpr-eval", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="cdpr4", help="robot name or YAML path")
    sub = parser.add_subparsers(dest="command", required=True)

    tune = sub.add_parser("tune", help="tune PID gains per control period")
    tune.add_argument("--dt", type=float, nargs="+", default=[0.1])
    tune.add_argument("--mode", default="fine", choices=["fine", "paper"])
    tune.add_argument("--evals", type=int, default=80, help="cost evaluations per dt")
    tune.add_argument("--out", type=Path, default=None)
    tune.set_defaults(func=_cmd_tune)

    table = sub.add_parser("table", help="evaluate controllers on trajectories")
    table.add_argument("--controllers", nargs="+", default=["pid"])
    table.add_argument("--trajectories", nargs="+", default=list(PAPER_TRAJECTORIES),
                       choices=PAPER_TRAJECTORIES)
    table.add_argument("--protocol", default="both", choices=["waypoint", "timed", "both"])
    table.add_argument("--dt", type=float, default=0.1)
    table.add_argument("--mode", default="fine", choices=["fine", "paper"])
    table.add_argument("--points", type=int, default=None, help="spiral points per segment")
    table.add_argument("--gains", type=Path, default=None, help="tuned PID gains YAML")
    table.add_argument("--out", type=Path, default=Path("results"))
    table.add_argument("--no-plots", action="store_true")
    table.set_defaults(func=_cmd_table)

    from cdpr_ros.evaluation.experiments import add_results_commands

    add_results_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (FileNotFoundError, ValueError, PolicyError) as exc:
        print(f"cdpr-eval: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
