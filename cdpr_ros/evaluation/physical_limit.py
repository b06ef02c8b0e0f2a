"""The physical-limit row: timed tracking at 10 Hz under model errors and in the other plant.

:func:`physical_limit_table` has the signature of an experiment of
:mod:`cdpr_ros.evaluation.experiments` (out folder, controllers, physics mode): it runs the
timed protocol on the paper's three trajectories for each controller, nominal, under each
:data:`CONDITIONS` entry (in the ``mode`` plant) and nominal in :data:`OTHER_PLANT` of ``mode``,
and writes ``<out>/physical_limit.{json,md}``. The model-based controller is meant to be in it
(``model_based``); its gains and the PID's come from their tuned tables (``gains``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.evaluation.experiments import CONDITIONS
from cdpr_ros.evaluation.reporting import markdown_table, write_table
from cdpr_ros.evaluation.runs import GainsFiles, evaluate
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES

OTHER_PLANT = {"fine": "paper", "paper": "fine", "mujoco": "fine"}


def physical_limit_table(out: Path, controllers: list[str], mode: str = "fine",
                         gains: GainsFiles = None,
                         trajectories: tuple[str, ...] = PAPER_TRAJECTORIES,
                         robot: RobotDescription | None = None,
                         mjcf: Path | None = None) -> dict:
    """Timed tracking, dt = 0.1 s: every condition in the ``mode`` plant, then nominal in the
    other plant; one row per (plant, condition, controller, trajectory). ``mjcf``: the
    mujoco plant's user model."""
    robot = robot or load_robot()
    rows = []
    runs = [(mode, label, realism) for label, realism in CONDITIONS.items()]
    runs.append((OTHER_PLANT[mode], "nominal", Realism()))
    for plant, label, realism in runs:
        table, _ = evaluate(controllers, list(trajectories), "timed", 0.1, plant, robot, gains,
                            realism=realism, mjcf=mjcf if plant == "mujoco" else None)
        rows += [{"plant": plant, "condition": label, **row} for row in table["rows"]]
    result = {"protocol": "timed", "dt": 0.1, "rows": rows}
    write_table(out / "physical_limit", result, physical_limit_markdown)
    return result


NOTES = [
    "Timed tracking at 10 Hz (circle 10 s, spirals 30 s, 2 s smooth start and stop, "
    "scored over the trajectory plus 2 s), the gains of each tuned table for 0.1 s.",
    "Conditions are not known to the controllers: mass error of the plant, Gaussian "
    "position noise on what they observe, every command applied one period late.",
]


def physical_limit_markdown(result: dict[str, Any]) -> str:
    """results/physical_limit.md from its JSON."""
    return markdown_table(result["rows"],
                          [("plant", "plant"), ("condition", "condition"),
                           ("controller", "controller"), ("trajectory", "trajectory"),
                           ("rms_m", "RMS (m)"), ("max_m", "max (m)"),
                           ("saturation_share", "saturated share")],
                          "Physical limit: timed tracking, dt = 0.1 s, under model errors", NOTES)
