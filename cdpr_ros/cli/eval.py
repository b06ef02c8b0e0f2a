"""``cdpr-eval``: tune PID gains and evaluate controllers in both protocols.

    cdpr-eval tune --dt 0.1 0.05                      # writes config/pid_gains.yaml
    cdpr-eval table --controllers pid trpo --protocol both --out results/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdpr_ros.evaluation.experiments import EXPERIMENTS, available_controllers
from cdpr_ros.evaluation.runs import write_protocol_table
from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import config_dir
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES
from cdpr_ros.rl.manifest import PolicyError

RESULTS_HELP = {"paper": "Table 1 (waypoint protocol) beside the paper's numbers",
                "tracking": "timed tracking table at 10 Hz",
                "sweep": "dt sweep with a fixed time budget (PID re-tuned per dt)",
                "robustness": "Table 1 under mass error, sensor noise and delay",
                "metrics": "write each shipped policy's metrics and thresholds into the "
                           "manifest",
                "all": "all of the above"}


def _cmd_tune(args: argparse.Namespace) -> int:
    from cdpr_ros.control.gains import save_gains
    from cdpr_ros.evaluation.tuning import tune_pid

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
        md = write_protocol_table(args.out, protocol, args.controllers, args.trajectories,
                                  args.dt, args.mode, robot, args.gains, args.points,
                                  plots=not args.no_plots)
        print(md.read_text())
    return 0


def _cmd_results(args: argparse.Namespace) -> int:
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    controllers = available_controllers(args.controllers)
    names = list(EXPERIMENTS) if args.command == "all" else [args.command]
    for name in names:
        print(f"== {name}: {', '.join(controllers)}", flush=True)
        EXPERIMENTS[name](out, controllers, args.mode)
    for md in ("paper_table.md", "tracking_table.md"):
        if (out / md).is_file() and set(names) & {"paper", "tracking"}:
            print((out / md).read_text())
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

    for name, text in RESULTS_HELP.items():
        cmd = sub.add_parser(name, help=text)
        cmd.add_argument("--controllers", nargs="+", default=None,
                         help="default: pid and every shipped policy")
        cmd.add_argument("--mode", default="fine", choices=["fine", "paper"])
        cmd.add_argument("--out", type=Path, default=Path("results"))
        cmd.set_defaults(func=_cmd_results)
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
