"""``cdpr-eval``: tune controller gains and evaluate controllers in both protocols.

    cdpr-eval tune --dt 0.1 0.05                      # writes config/pid_gains.yaml
    cdpr-eval tune --controller model_based           # writes config/model_based_gains.yaml
    cdpr-eval table --controllers pid trpo --protocol both --out results/
    cdpr-eval all                                     # every results/ table (see `all -h`)
    cdpr-eval tracking --plant mujoco --robot cdpr4_box  # any table on MuJoCo (--mujoco-model)
    cdpr-eval mujoco-table                            # every controller in four MuJoCo plants
    cdpr-eval paper-table --authors-models DIR        # the authors' models, paper-exact plant
    cdpr-eval foreign MODEL.zip --algo trpo --obs 9 --action continuous --dt 0.1 \
        --plant paper_exact --points 120               # any SB3 zip, its spaces declared
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cdpr_ros.cli import interruptible
from cdpr_ros.cli.eval_plant import add_mujoco_table, add_plant_options, plant_options
from cdpr_ros.evaluation.experiments import (
    EXPERIMENTS,
    available_controllers,
    evaluate_foreign,
    paper_exact_table,
)
from cdpr_ros.evaluation.foreign import ACTION_TYPES, OBSERVATION_LAYOUTS, ForeignSpaces
from cdpr_ros.evaluation.runs import write_protocol_table
from cdpr_ros.evaluation.tuning import TUNABLE
from cdpr_ros.model.dynamics import PLANT_MODES
from cdpr_ros.model.robot import load_robot
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, invoked_as
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES
from cdpr_ros.rl.algorithms import ALGORITHMS
from cdpr_ros.rl.manifest import PolicyError

AUTHORS_MODELS_ENV = "CDPR_AUTHORS_MODELS"
RESULTS_HELP = {"paper": "Table 1 (waypoint protocol) beside the paper's numbers",
                "tracking": "timed tracking table at 10 Hz",
                "sweep": "dt sweep with a fixed time budget (pid and model_based tuned per "
                         "dt), in both plants",
                "robustness": "Table 1 under mass error, sensor noise and delay, in both "
                              "plants",
                "metrics": "write each shipped policy's metrics into the manifest",
                "all": f"all of the above ({', '.join(EXPERIMENTS)}), then physical-limit, "
                       f"robust-targets, mujoco-table, and paper-table if "
                       f"${AUTHORS_MODELS_ENV} is set"}
MODE_HELP = ("plant of paper, tracking and metrics (and of physical-limit under all); sweep and "
             "robustness always run both plants, fine and paper (default fine)")
PHYSICAL_LIMIT_CONTROLLERS = ["pid", "model_based", "trpo_track", "ppo_track"]
PAPER_EXACT_CONTROLLERS = ["pid", "pid_retuned", "model_based", "model_based_retuned", "trpo",
                           "trpo_track", "ppo", "ppo_discrete", "ppo_track", "td3", "ddpg"]
"""What ``cdpr-eval all`` runs beside the authors' models in paper-table (the policies trained
at dt = 0.1 s, and PID and model_based on their fine-plant and their paper-plant gains)."""


def paper_table_plan(environ: Mapping[str, str]) -> tuple[Path | None, str]:
    """Whether ``cdpr-eval all`` runs paper-table: the authors' models folder from
    ``$CDPR_AUTHORS_MODELS`` and the line to print, or None and the line saying why it is
    skipped. A folder that is set but missing is an error (before anything runs)."""
    folder = environ.get(AUTHORS_MODELS_ENV, "").strip()
    if not folder:
        return None, (f"== paper-table skipped: ${AUTHORS_MODELS_ENV} is not set (the "
                      "authors' models are not shipped; set it to the folder of their "
                      "notebooks/models/ files); paper_exact_table.* left as they are")
    path = Path(folder)
    if not path.is_dir():
        raise FileNotFoundError(f"${AUTHORS_MODELS_ENV}: authors' models folder not found: "
                                f"{path}")
    return path, f"== paper-table: the authors' models in {path}"


def results_plan(runs: Mapping[str, list[str]]) -> list[Stage]:
    """The stages of ``cdpr-eval all`` (and of one experiment): each experiment's
    evaluation runs (controller x trajectory x condition) for its controllers ``runs[name]``."""
    from cdpr_ros.evaluation.experiments import (
        AUTHORS_MODELS,
        BOTH_PLANTS,
        CONDITIONS,
        PAPER_SPIRAL_POINTS,
        SWEEP_DTS,
    )
    from cdpr_ros.evaluation.mujoco_table import RUNS_PER_CONTROLLER
    from cdpr_ros.evaluation.robust_targets import TARGETS
    from cdpr_ros.rl.manifest import read_manifest

    trajectories = len(PAPER_TRAJECTORIES)
    per_controller = {
        "paper": trajectories, "tracking": trajectories,
        "sweep": len(BOTH_PLANTS) * len(SWEEP_DTS) * 2,  # the circle, both protocols
        "robustness": len(BOTH_PLANTS) * len(CONDITIONS) * trajectories,
        "metrics": trajectories + 1,  # waypoint on each, timed on the circle
        "physical-limit": (len(CONDITIONS) + 1) * trajectories,
        "robust-targets": len(TARGETS) * trajectories,
        "mujoco-table": RUNS_PER_CONTROLLER,
        "paper-table": len(PAPER_SPIRAL_POINTS) * trajectories}
    stages = []
    for name, who in runs.items():
        if name == "metrics":
            who = [c for c in who if c in read_manifest()["policies"]]
        total = per_controller[name] * len(who)
        if name == "paper-table":
            total += len(AUTHORS_MODELS) * trajectories
        stages.append(Stage(name, total))
    return stages


def _cmd_tune(args: argparse.Namespace) -> int:
    import yaml

    from cdpr_ros.control.gains import GAIN_TYPES, default_gains_file, load_table, save_gains
    from cdpr_ros.evaluation.tuning import tune

    if args.restarts < 0:
        raise ValueError(f"--restarts must be >= 0, got {args.restarts}")
    robot = load_robot(args.robot)
    out = args.out or default_gains_file(args.controller)
    table = {}
    # cost evaluations per dt: at most the budget of each Nelder-Mead run
    stages = [Stage(f"{args.controller} dt={dt:g} s", args.evals * (1 + args.restarts),
                    "evaluations") for dt in args.dt]
    with Progress("cdpr-eval tune", stages) as progress:
        for dt, stage in zip(args.dt, stages, strict=True):
            with progress.stage(stage.name):
                start = (load_table(GAIN_TYPES[args.controller], None, dt)
                         if args.start == "table" else None)
                gains, cost = tune(args.controller, robot, dt, args.mode, start=start,
                                   max_evals=args.evals, objective=args.objective,
                                   restarts=args.restarts)
                progress.finish()  # converged, or its restarts stopped early
                progress.note(f"kp={gains.kp:.3f} ki={gains.ki:.3f} kd={gains.kd:.3f} "
                              f"(tuning cost {cost:.5f} m)")
            table[dt] = (gains, cost)
    save_gains(out, table, args.mode)
    if args.objective != "both" or args.restarts or args.start != "default":
        data = yaml.safe_load(out.read_text())
        data["objective"] = args.objective
        data["command"] = (
            f"cdpr-eval tune --controller {args.controller} --dt "
            f"{' '.join(f'{dt:g}' for dt in args.dt)} --mode {args.mode} --evals {args.evals} "
            f"--objective {args.objective} --start {args.start} --restarts {args.restarts}")
        out.write_text(yaml.safe_dump(data, sort_keys=False))
    print(f"wrote {out}")
    return 0


def _cmd_table(args: argparse.Namespace) -> int:
    plant, mjcf = plant_options(args)
    robot = load_robot(args.robot)
    protocols = ["waypoint", "timed"] if args.protocol == "both" else [args.protocol]
    runs = len(args.controllers) * len(args.trajectories)
    tables = []
    with Progress("cdpr-eval table", [Stage(p, runs) for p in protocols]) as progress:
        for protocol in protocols:
            with progress.stage(protocol):
                tables.append(write_protocol_table(
                    args.out, protocol, args.controllers, args.trajectories, args.dt,
                    plant, robot, args.gains, args.points, plots=not args.no_plots,
                    mjcf=mjcf))
    for md in tables:  # the tables at the end, after the progress
        print(md.read_text())
    return 0


def _cmd_results(args: argparse.Namespace) -> int:
    plant, mjcf = plant_options(args)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    controllers = available_controllers(args.controllers)
    run_all = args.command == "all"
    authors, plan = paper_table_plan(os.environ) if run_all else (None, "")
    names = list(EXPERIMENTS) if run_all else [args.command]
    if plant == "mujoco" and "metrics" in names:
        if not run_all:
            raise ValueError("metrics writes the manifest's metrics, measured in the point-mass "
                             "plants: not with --plant mujoco (see cdpr-eval mujoco-table)")
        names.remove("metrics")
        print("== metrics skipped: the manifest's metrics are not measured in mujoco",
              flush=True)
    from cdpr_ros.evaluation.mujoco_table import mujoco_table, table_controllers
    from cdpr_ros.evaluation.physical_limit import physical_limit_table
    from cdpr_ros.evaluation.robust_targets import DEFAULT_CONTROLLERS, robust_targets_table

    runs = {name: controllers for name in names}
    if run_all:
        runs["physical-limit"] = args.controllers or PHYSICAL_LIMIT_CONTROLLERS
        runs["robust-targets"] = args.controllers or DEFAULT_CONTROLLERS
        runs["mujoco-table"] = table_controllers(args.controllers)
        if authors is not None:
            runs["paper-table"] = args.controllers or PAPER_EXACT_CONTROLLERS
        print(plan, flush=True)
    options: dict[str, Any] = {"robot": load_robot(args.robot), "mjcf": mjcf}
    plants = {"plants": (plant,)} if args.plant else {}  # sweep, robustness: both by default
    with Progress(f"cdpr-eval {args.command}", results_plan(runs)) as progress:
        for name, who in runs.items():
            with progress.stage(name):
                if name == "metrics":
                    EXPERIMENTS[name](out, who, plant)
                elif name in ("sweep", "robustness"):
                    EXPERIMENTS[name](out, who, plant, **plants, **options)
                elif name in EXPERIMENTS:
                    EXPERIMENTS[name](out, who, plant, **options)
                elif name == "physical-limit":
                    physical_limit_table(out, who, plant, **options)
                elif name == "robust-targets":
                    robust_targets_table(out, who, plant, **options)
                elif name == "mujoco-table":
                    mujoco_table(out, who)
                elif authors is not None:
                    paper_exact_table(out, authors, who)
    for md in ("paper_table.md", "tracking_table.md"):
        if (out / md).is_file() and set(names) & {"paper", "tracking"}:
            print((out / md).read_text())
    return 0


def _cmd_physical_limit(args: argparse.Namespace) -> int:
    from cdpr_ros.evaluation.physical_limit import physical_limit_table

    plant, mjcf = plant_options(args)
    args.out.mkdir(parents=True, exist_ok=True)
    plan = results_plan({"physical-limit": args.controllers})
    with Progress("cdpr-eval physical-limit", plan) as progress, \
            progress.stage("physical-limit"):
        physical_limit_table(args.out, args.controllers, plant, robot=load_robot(args.robot),
                             mjcf=mjcf)
    print((args.out / "physical_limit.md").read_text())
    return 0


def _cmd_robust_targets(args: argparse.Namespace) -> int:
    from cdpr_ros.evaluation.robust_targets import DEFAULT_CONTROLLERS, robust_targets_table

    plant, mjcf = plant_options(args)
    args.out.mkdir(parents=True, exist_ok=True)
    controllers = args.controllers or DEFAULT_CONTROLLERS
    plan = results_plan({"robust-targets": controllers})
    with Progress("cdpr-eval robust-targets", plan) as progress, \
            progress.stage("robust-targets"):
        robust_targets_table(args.out, controllers, plant, robot=load_robot(args.robot),
                             mjcf=mjcf)
    print((args.out / "robust_targets.md").read_text())
    return 0


def _cmd_paper_table(args: argparse.Namespace) -> int:
    folder = args.authors_models or os.environ.get(AUTHORS_MODELS_ENV)
    if not folder:
        raise ValueError(f"--authors-models is required (or set {AUTHORS_MODELS_ENV}): the "
                         f"folder holding the authors' notebooks/models/ files")
    retuned: dict[str, Path] = {}
    for item in args.retuned_gains or []:
        kind, sep, path = item.partition("=")
        if not sep or kind not in TUNABLE or not path:
            raise ValueError(f"--retuned-gains takes KIND=FILE with KIND one of "
                             f"{', '.join(TUNABLE)}, got {item!r}")
        retuned[kind] = Path(path)
    paper_exact_table(args.out, Path(folder), args.controllers, args.gains, retuned or None)
    print((args.out / "paper_exact_table.md").read_text())
    return 0


def _cmd_foreign(args: argparse.Namespace) -> int:
    if args.action == "discrete" and args.levels is None:
        raise ValueError("--levels is required with --action discrete (levels per cable)")
    if args.action == "continuous" and args.levels is not None:
        raise ValueError("--levels is for --action discrete only")
    spaces = ForeignSpaces(obs_dim=args.obs, action=args.action, levels=args.levels,
                           dt=args.dt, plant=args.plant)
    protocols = ("waypoint", "timed") if args.protocol == "both" else (args.protocol,)
    _, markdown = evaluate_foreign(args.model, args.algo, spaces, args.trajectories,
                                   args.points, protocols, args.out)
    print(markdown)
    return 0


def _add_foreign(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser(
        "foreign", help="evaluate an SB3 / sb3-contrib zip that no manifest lists",
        description="Evaluate a local SB3 / sb3-contrib zip (or its unzipped folder) with its "
                    "spaces declared by the flags below. Loading unpickles the zip: use it "
                    "only on a file you trust. The nodes never load a zip.")
    cmd.add_argument("model", type=Path, help="the zip (or unzipped model folder)")
    cmd.add_argument("--algo", required=True, choices=ALGORITHMS)
    cmd.add_argument("--obs", required=True, type=int, choices=sorted(OBSERVATION_LAYOUTS),
                     help="; ".join(f"{k}: {v}" for k, v in OBSERVATION_LAYOUTS.items()))
    cmd.add_argument("--action", required=True, choices=ACTION_TYPES,
                     help="continuous: Box in [-1, 1] onto 0..max tension; discrete: levels")
    cmd.add_argument("--levels", type=int, default=None, help="tension levels per cable "
                     "(discrete)")
    cmd.add_argument("--dt", required=True, type=float, help="control period (s)")
    cmd.add_argument("--plant", required=True, choices=PLANT_MODES)
    cmd.add_argument("--trajectories", nargs="+", default=list(PAPER_TRAJECTORIES),
                     choices=PAPER_TRAJECTORIES, help="run in this order on one plant")
    cmd.add_argument("--points", type=int, default=None,
                     help="spiral points per segment (default 60; the paper's TRPO: 120)")
    cmd.add_argument("--protocol", default="waypoint", choices=["waypoint", "timed", "both"])
    cmd.add_argument("--out", type=Path, default=None, help="write <OUT>.json and <OUT>.md")
    cmd.set_defaults(func=_cmd_foreign)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cdpr-eval", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="cdpr4", help="robot name or YAML path")
    sub = parser.add_subparsers(dest="command", required=True)

    tune = sub.add_parser("tune", help="tune a controller's gains per control period")
    tune.add_argument("--controller", default="pid", choices=sorted(TUNABLE),
                      help="which controller's gains (default pid); written to "
                           "config/<controller>_gains.yaml unless --out")
    tune.add_argument("--dt", type=float, nargs="+", default=[0.1])
    tune.add_argument("--mode", default="fine", choices=["fine", "paper"])
    tune.add_argument("--evals", type=int, default=80, help="cost evaluations per dt (a run)")
    tune.add_argument("--objective", default="both", choices=["both", "waypoint"],
                      help="both: waypoint and timed tracking (the nodes' gains); waypoint: the "
                           "waypoint protocol only (Table 1's, for the paper plant's gains)")
    tune.add_argument("--start", default="default", choices=["default", "table"],
                      help="start point: the controller's default for each dt, or its gains "
                           "table in config/ (tuned in the fine plant)")
    tune.add_argument("--restarts", type=int, default=0,
                      help="more Nelder-Mead runs from the best point while one still lowers "
                           "the cost by > 1 um")
    tune.add_argument("--out", type=Path, default=None)
    tune.set_defaults(func=_cmd_tune)

    table = sub.add_parser("table", help="evaluate controllers on trajectories")
    table.add_argument("--controllers", nargs="+", default=["pid"])
    table.add_argument("--trajectories", nargs="+", default=list(PAPER_TRAJECTORIES),
                       choices=PAPER_TRAJECTORIES)
    table.add_argument("--protocol", default="both", choices=["waypoint", "timed", "both"])
    table.add_argument("--dt", type=float, default=0.1)
    table.add_argument("--mode", default="fine", choices=["fine", "paper"])
    add_plant_options(table)
    table.add_argument("--points", type=int, default=None, help="spiral points per segment")
    table.add_argument("--gains", type=Path, default=None,
                       help="tuned PID gains YAML (model_based reads its own table)")
    table.add_argument("--out", type=Path, default=Path("results"))
    table.add_argument("--no-plots", action="store_true")
    table.set_defaults(func=_cmd_table)

    for name, text in RESULTS_HELP.items():
        cmd = sub.add_parser(name, help=text, description=text)
        cmd.add_argument("--controllers", nargs="+", default=None,
                         help="default: pid, model_based and every shipped policy (under "
                              "all, physical-limit's default is its own)")
        cmd.add_argument("--mode", default="fine", choices=["fine", "paper"], help=MODE_HELP)
        add_plant_options(cmd)
        cmd.add_argument("--out", type=Path, default=Path("results"))
        cmd.set_defaults(func=_cmd_results)

    limit = sub.add_parser("physical-limit", help="timed tracking of the model-based "
                           "controller beside others, under model errors and in the other "
                           "plant (results/physical_limit.*)")
    limit.add_argument("--controllers", nargs="+", default=PHYSICAL_LIMIT_CONTROLLERS)
    limit.add_argument("--mode", default="fine", choices=["fine", "paper"])
    add_plant_options(limit)
    limit.add_argument("--out", type=Path, default=Path("results"))
    limit.set_defaults(func=_cmd_physical_limit)

    robust = sub.add_parser("robust-targets", help="issue #14's targets: timed tracking under "
                            "latency, mass error, other dt, the paper plant and noise "
                            "(results/robust_targets.*)")
    robust.add_argument("--controllers", nargs="+", default=None,
                        help="default: pid, model_based, ppo_track, trpo_track, ppo_residual")
    add_plant_options(robust)
    robust.add_argument("--mode", default="fine", choices=["fine", "paper"],
                        help="plant of every condition but the paper-plant one")
    robust.add_argument("--out", type=Path, default=Path("results"))
    robust.set_defaults(func=_cmd_robust_targets)

    paper = sub.add_parser("paper-table", help="Table 1 in the paper-exact plant: the authors' "
                           "models (a folder you give) and ours, in the authors' order")
    paper.add_argument("--authors-models", default=None,
                       help=f"folder of the authors' notebooks/models/ files (default: "
                            f"${AUTHORS_MODELS_ENV})")
    paper.add_argument("--controllers", nargs="+", default=[],
                       help="ours to run beside them (default: none): policy names; pid and "
                            "model_based on their package tables (config/<kind>_gains.yaml, "
                            "tuned in the fine plant, what the nodes run); pid_retuned and "
                            "model_based_retuned on the tables re-tuned for this plant "
                            "(config/<kind>_gains_paper.yaml, see --retuned-gains)")
    paper.add_argument("--gains", type=Path, default=None,
                       help="another tuned PID gains YAML for the pid rows")
    paper.add_argument("--retuned-gains", nargs="+", default=None, metavar="KIND=FILE",
                       help="gains YAML for the <kind>_retuned rows (default: "
                            "config/<kind>_gains_paper.yaml); it must have been tuned in the "
                            "paper plant (cdpr-eval tune --mode paper)")
    paper.add_argument("--out", type=Path, default=Path("results"))
    paper.set_defaults(func=_cmd_paper_table)
    _add_foreign(sub)
    add_mujoco_table(sub)
    _add_box_statics(sub)
    _add_render(sub)
    return parser


def _cmd_render(args: argparse.Namespace) -> int:
    from cdpr_ros.visualization import render

    reason = render.gl_unavailable()  # before the run: nothing to draw it with
    if reason:
        print(f"cdpr-eval render: {reason}", file=sys.stderr)
        return 2
    robot = load_robot(args.robot)
    recording = render.record(robot if args.end_effector == "yaml" else render.with_box(robot),
                              args.controller, args.trajectory, args.dt, args.seconds)
    gif, png = render.render_run(recording, args.out, args.width, args.height, args.frame_at)
    print(f"wrote {gif} and {png}: {recording.summary()}")
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser("render", help="pictures of a run on the MuJoCo plant: an animated "
                         "GIF and a PNG frame (offscreen OpenGL: EGL or OSMesa)")
    cmd.add_argument("--robot", default=argparse.SUPPRESS, help="robot name or YAML path")
    cmd.add_argument("--controller", default="pid", help="pid, model_based or a policy name")
    cmd.add_argument("--trajectory", default="circle", choices=PAPER_TRAJECTORIES)
    cmd.add_argument("--end-effector", default="box", choices=["box", "yaml"],
                     help="box (default): a 10 cm cube tied at its corners where the YAML "
                          "describes no box; yaml: the robot YAML as it is")
    cmd.add_argument("--dt", type=float, default=0.1, help="control period (s)")
    cmd.add_argument("--seconds", type=float, default=None,
                     help="length of the run (default: the trajectory's duration + 2 s)")
    cmd.add_argument("--width", type=int, default=480, help="pixels of each of the two views")
    cmd.add_argument("--height", type=int, default=360)
    cmd.add_argument("--frame-at", type=float, default=None,
                     help="time (s) of the PNG frame (default: 70 %% of the trajectory)")
    cmd.add_argument("--out", type=Path, default=Path("results/render"))
    cmd.set_defaults(func=_cmd_render)


def _cmd_box_statics(args: argparse.Namespace) -> int:
    from cdpr_ros.evaluation.box_statics_table import box_statics_table

    box_statics_table(args.out, args.grid, args.plane_grid)
    print((args.out / "box_statics.md").read_text())
    return 0


def _add_box_statics(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser("box-statics", help="rests of a box end effector per attachment "
                         "geometry over the workspace (results/box_statics.*)")
    cmd.add_argument("--grid", type=int, default=5, help="points per axis of the workspace")
    cmd.add_argument("--plane-grid", type=int, default=9,
                     help="points per axis on the tracking plane z = 1 m")
    cmd.add_argument("--out", type=Path, default=Path("results"))
    cmd.set_defaults(func=_cmd_box_statics)


@interruptible("cdpr-eval")
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    try:
        with invoked_as(command_line("cdpr-eval", argv)):  # recorded in every results file
            return args.func(args)
    except (FileNotFoundError, ValueError, PolicyError) as exc:
        print(f"cdpr-eval: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
