"""``cdpr-eval``'s plant options (``--plant``, ``--mujoco-model``, ``--robot`` after the
command) and its ``mujoco-table`` command (:mod:`cdpr_ros.evaluation.mujoco_table`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cdpr_ros.model.plants import ALL_PLANTS, make_plant
from cdpr_ros.model.robot import load_robot
from cdpr_ros.progress import Progress, Stage

PLANT_HELP = (f"the plant, one of {', '.join(ALL_PLANTS)} (default: --mode; --plant is the "
              "newer name and wins); mujoco builds the MuJoCo model from the robot "
              "description (--robot) or loads --mujoco-model. Given, sweep and robustness run "
              "this plant alone; metrics (the manifest's) takes no mujoco")
def add_plant_options(cmd: argparse.ArgumentParser) -> None:
    """``--plant``, ``--mujoco-model`` and ``--robot`` (also after the command) of a table."""
    cmd.add_argument("--plant", default=None, metavar="PLANT", help=PLANT_HELP)
    cmd.add_argument("--mujoco-model", type=Path, default=None, metavar="MAPPING.yaml",
                     help="a user's MJCF through its mapping YAML (config/"
                          "mujoco_mapping_example.yaml), checked against the robot; with "
                          "--plant mujoco")
    cmd.add_argument("--robot", default=argparse.SUPPRESS,
                     help="robot name or YAML path (as before the command)")


def plant_options(args: argparse.Namespace) -> tuple[str, Path | None]:
    """The plant (``--plant``, else ``--mode``) and the MuJoCo model mapping, checked before
    anything runs (a one-line error naming what is wrong)."""
    plant = args.plant or args.mode
    if plant not in ALL_PLANTS:
        raise ValueError(f"--plant must be one of {', '.join(ALL_PLANTS)}, got {plant!r}")
    mjcf = args.mujoco_model
    if mjcf is not None:
        if plant != "mujoco":
            raise ValueError(f"--mujoco-model {mjcf} needs --plant mujoco, not {plant}")
        if not mjcf.is_file():
            raise FileNotFoundError(f"--mujoco-model: no such file: {mjcf}")
        make_plant(load_robot(args.robot), 1, "mujoco", mjcf=mjcf)  # checked against it
    return plant, mjcf


def _cmd_mujoco_table(args: argparse.Namespace) -> int:
    from cdpr_ros.evaluation.mujoco_table import (
        RUNS_PER_CONTROLLER,
        mujoco_table,
        table_controllers,
    )

    args.out.mkdir(parents=True, exist_ok=True)
    controllers = table_controllers(args.controllers)
    plan = [Stage("mujoco-table", RUNS_PER_CONTROLLER * len(controllers))]
    with Progress("cdpr-eval mujoco-table", plan) as progress, progress.stage("mujoco-table"):
        mujoco_table(args.out, controllers)
    print((args.out / "mujoco_table.md").read_text())
    return 0


def add_mujoco_table(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser("mujoco-table", help="every controller in four MuJoCo plants, point "
                         "mass to box on elastic cables, both protocols "
                         "(results/mujoco_table.*)")
    cmd.add_argument("--controllers", nargs="+", default=None,
                     help="default: pid, model_based, every shipped policy, and "
                          "box_model_based where it is known")
    cmd.add_argument("--out", type=Path, default=Path("results"))
    cmd.set_defaults(func=_cmd_mujoco_table)
