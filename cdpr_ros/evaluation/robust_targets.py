"""Issue #14's targets for a robust controller, measured: timed tracking under each condition.

:func:`robust_targets_table` has the signature of an experiment of
:mod:`cdpr_ros.evaluation.experiments` (out folder, controllers, physics mode; the mode is the
plant of every condition but the one that names its own). It runs timed tracking of the
paper's three trajectories (circle 10 s, spirals 30 s) for each controller under each
:data:`TARGETS` condition and writes ``<out>/robust_targets.{json,md}``: every RMS, the
condition's target on the circle (and on the spirals where it has one) and whether it is met.
Nothing is tuned or trained per condition: the tuned controllers take their tables' gains for
the condition's dt, a policy runs as shipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr_ros.evaluation.reporting import markdown_table, write_table
from cdpr_ros.evaluation.runs import GainsFiles, evaluate
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES

DEFAULT_CONTROLLERS = ["pid", "model_based", "ppo_track", "trpo_track", "ppo_residual"]


@dataclass(frozen=True)
class Condition:
    """One row of issue #14's target table: the plant and timing it changes, and the target
    RMS (m) on the circle and, where it sets one, on the spirals."""

    label: str
    target_circle_m: float
    target_spirals_m: float | None = None
    dt: float = 0.1
    plant: str | None = None  # None: the experiment's mode
    realism: Realism = field(default_factory=Realism)
    max_latency: float = 0.0


TARGETS = (
    Condition("nominal, 10 Hz", 0.003, 0.005),
    Condition("command latency U(0, 30 ms)", 0.005, max_latency=0.03),
    Condition("mass -20 %", 0.008, realism=Realism(mass_error=-0.2)),
    Condition("mass +20 %", 0.008, realism=Realism(mass_error=0.2)),
    Condition("dt 0.02 s", 0.005, dt=0.02),
    Condition("dt 0.05 s", 0.005, dt=0.05),
    Condition("dt 0.2 s", 0.005, dt=0.2),
    Condition("dt 0.3 s", 0.02, dt=0.3),
    Condition("paper plant (explicit Euler at dt)", 0.02, plant="paper"),
    Condition("noise: 1 mm position, 0.2 N tension", 0.006,
              realism=Realism(sensor_noise=0.001, actuation_noise=0.2)),
)
"""Issue #14's table, in its order; the paper plant is the sim-to-sim row (its quirks of the
waypoint protocol, ``paper_exact``, play no part in timed tracking)."""


def met(condition: Condition, trajectory: str, rms: float) -> bool | None:
    """Whether ``rms`` (m) meets the condition's target on ``trajectory`` (None: no target)."""
    target = condition.target_circle_m if trajectory == "circle" else condition.target_spirals_m
    return None if target is None else bool(rms <= target)


def robust_targets_table(out: Path, controllers: list[str], mode: str = "fine",
                         gains: GainsFiles = None,
                         conditions: tuple[Condition, ...] = TARGETS,
                         trajectories: tuple[str, ...] = PAPER_TRAJECTORIES,
                         robot: RobotDescription | None = None,
                         mjcf: Path | None = None) -> dict:
    """Timed tracking of ``trajectories`` by ``controllers`` under each of ``conditions``;
    one row per (condition, controller, trajectory) with its target and whether it is met.
    ``mjcf``: the mujoco plant's user model."""
    robot = robot or load_robot()
    rows = []
    for cond in conditions:
        plant = cond.plant or mode
        table, _ = evaluate(controllers, list(trajectories), "timed", cond.dt, plant, robot,
                            gains, realism=cond.realism, max_latency=cond.max_latency,
                            mjcf=mjcf if plant == "mujoco" else None)
        for row in table["rows"]:
            target = (cond.target_circle_m if row["trajectory"] == "circle"
                      else cond.target_spirals_m)
            rows.append({"condition": cond.label, "plant": plant, "dt": cond.dt, **row,
                         "target_m": target, "met": met(cond, row["trajectory"], row["rms_m"])})
    notes = ["Issue #14's conditions and targets (the target is on the circle; the nominal row "
             "also sets one on the spirals). Timed tracking: circle once in 10 s, spirals in "
             "30 s, 2 s smooth start and stop, scored over the trajectory plus 2 s.",
             "Latency: each command takes effect U(0, 30 ms) after the state it was computed "
             "from, the previous tensions held until then (seeded).",
             "pid and model_based: their tuned tables' gains (fine plant) for the nearest dt; "
             "policies as shipped (trained at dt 0.1 s, fine plant)."]
    result = {"protocol": "timed", "rows": rows, "notes": notes}
    write_table(out / "robust_targets", result, robust_targets_markdown)
    return result


def robust_targets_markdown(result: dict[str, Any]) -> str:
    """results/robust_targets.md from its JSON."""
    return markdown_table(result["rows"],
                          [("condition", "condition"), ("plant", "plant"), ("dt", "dt (s)"),
                           ("controller", "controller"), ("trajectory", "trajectory"),
                           ("rms_m", "RMS (m)"), ("target_m", "target (m)"), ("met", "met")],
                          "Issue #14's targets: timed tracking under each condition",
                          result["notes"])
