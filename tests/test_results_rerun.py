"""The deterministic results tables, re-run: a fixed, cheap subset of every table's rows (the
circle, at least one row per table and per plant, policies included) recomputed by the code as
it is and compared with the shipped file exactly. A change of code, gains or policy that moves
a shipped number fails here until the file is regenerated (``cdpr-eval all``).

Tables: Table 1 in the fine plant (paper_table) and in the paper-exact plant (our rows of
paper_exact_table: the authors' models are not shipped), timed tracking, the dt sweep and the
robustness table in both plants, the physical limit, issue #14's robust targets, the MuJoCo
table (two of its plants) and the servo bus wire times.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from cdpr_ros.evaluation.experiments import (
    CONDITIONS,
    PAPER_CIRCLE_POINTS,
    PAPER_ROW,
    PAPER_TABLE,
    dt_sweep,
    robustness,
    table_1_controller,
)
from cdpr_ros.evaluation.mujoco_table import CASES as MUJOCO_CASES
from cdpr_ros.evaluation.mujoco_table import mujoco_table
from cdpr_ros.evaluation.physical_limit import physical_limit_table
from cdpr_ros.evaluation.protocols import run_in_authors_order
from cdpr_ros.evaluation.robust_targets import TARGETS, robust_targets_table
from cdpr_ros.evaluation.runs import evaluate
from cdpr_ros.hardware import timing
from cdpr_ros.model.robot import load_robot
from cdpr_ros.reference.trajectories import waypoints
from cdpr_ros.rl.task import TaskConfig

RESULTS = Path(__file__).resolve().parents[1] / "results"
REGENERATE = "regenerate the results with `cdpr-eval all`"


def shipped(name: str, *key: str) -> dict[tuple, dict[str, Any]]:
    """The shipped rows of results/<name>, by the values of ``key``."""
    rows = json.loads((RESULTS / name).read_text())["rows"]
    return {tuple(r[k] for k in key): r for r in rows}


def assert_written(folder: Path, name: str) -> None:
    """The writer's output in ``folder`` has the keys its registry entry lists and its .md is
    the JSON rendered (what tests/test_results_files.py holds the shipped file to)."""
    from cdpr_ros.provenance import entry_for, render

    data = json.loads((folder / name).read_text())
    entry = entry_for(name)
    assert data.keys() == entry.keys, f"{name}: the registry's keys are not the writer's"
    markdown = entry.markdown_function()
    if markdown is not None:
        assert (folder / name).with_suffix(".md").read_text() == render(markdown, data)


def assert_rows(name: str, key: tuple[str, ...], rows: list[dict[str, Any]],
                ignore: frozenset[str] = frozenset()) -> None:
    """Each of ``rows`` equals its shipped row of results/<name>, value for value."""
    assert rows, "nothing recomputed"
    table = shipped(name, *key)
    for row in rows:
        ident = tuple(row[k] for k in key)
        assert ident in table, f"results/{name}: no row {dict(zip(key, ident, strict=True))}"
        ship = {k: v for k, v in table[ident].items() if k not in ignore}
        moved = {k: (ship.get(k), row.get(k)) for k in ship.keys() | row.keys()
                 if ship.get(k) != row.get(k)}
        assert not moved, (f"results/{name} {dict(zip(key, ident, strict=True))}: "
                           f"(shipped, now) {moved}; {REGENERATE}")


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def test_table_1_fine_plant(robot):
    """paper_table: waypoint protocol, dt = 0.1 s, fine plant, the circle."""
    table, _ = evaluate(["pid", "model_based", "ppo_track", "trpo"], ["circle"], "waypoint",
                        0.1, "fine", robot)
    for row in table["rows"]:
        row["paper_rms_m"] = PAPER_TABLE.get(PAPER_ROW.get(row["controller"], ""), {}).get(
            row["trajectory"])
    assert_rows("paper_table.json", ("controller", "trajectory"), table["rows"])


def test_table_1_paper_exact_plant(robot):
    """paper_exact_table, our rows: the hover test, then the circle, in the authors' order."""
    rows = []
    for name in ("pid_retuned", "model_based", "trpo"):
        controller, _ = table_1_controller(name, robot)
        results = run_in_authors_order(controller, robot,
                                       {"circle": waypoints("circle", PAPER_CIRCLE_POINTS)},
                                       TaskConfig(dt=0.1, mode="paper_exact"))
        rows.append({"controller": name, "trajectory": "circle", "spiral_points": None,
                     **results["circle"].summary()})
    assert_rows("paper_exact_table.json", ("controller", "trajectory", "spiral_points"), rows)


def test_tracking_table(robot):
    table, _ = evaluate(["pid", "ppo_track", "ppo_residual"], ["circle"], "timed", 0.1, "fine",
                        robot)
    assert_rows("tracking_table.json", ("controller", "trajectory"), table["rows"])


def test_dt_sweep_both_plants(tmp_path):
    result = dt_sweep(tmp_path, ["model_based", "ppo_track"], "fine", dts=(0.5,),
                      plants=("fine", "paper"))
    assert {r["plant"] for r in result["rows"]} == {"fine", "paper"}
    assert_rows("dt_sweep.json", ("plant", "dt", "protocol", "controller", "trajectory"),
                result["rows"])
    assert_written(tmp_path, "dt_sweep.json")


def test_robustness_both_plants(tmp_path):
    result = robustness(tmp_path, ["model_based", "ppo_track"], "fine",
                        plants=("fine", "paper"), trajectories=("circle",),
                        conditions={"one-period delay": CONDITIONS["one-period delay"]})
    assert_rows("robustness.json", ("plant", "condition", "controller", "trajectory"),
                result["rows"])
    assert_written(tmp_path, "robustness.json")


def test_physical_limit(tmp_path):
    """Every condition in the fine plant and nominal in the paper plant, on the circle."""
    result = physical_limit_table(tmp_path, ["model_based", "ppo_track"], "fine",
                                  trajectories=("circle",))
    assert_rows("physical_limit.json", ("plant", "condition", "controller", "trajectory"),
                result["rows"])
    assert_written(tmp_path, "physical_limit.json")


def test_robust_targets(tmp_path):
    """The seeded latency, a dt the policies were not trained at, and the paper plant."""
    by_label = {c.label: c for c in TARGETS}
    conditions = tuple(by_label[label] for label in (
        "command latency U(0, 30 ms)", "dt 0.3 s", "paper plant (explicit Euler at dt)"))
    result = robust_targets_table(tmp_path, ["pid", "ppo_residual"], "fine",
                                  conditions=conditions, trajectories=("circle",))
    assert_rows("robust_targets.json", ("condition", "controller", "trajectory"),
                result["rows"])
    assert_written(tmp_path, "robust_targets.json")


def test_mujoco_table(tmp_path):
    """The point mass (a) and the box on elastic cables (c), both protocols, the circle."""
    result = mujoco_table(tmp_path, ["pid", "model_based"],
                          cases=(MUJOCO_CASES[0], MUJOCO_CASES[2]), trajectories=("circle",))
    assert {r["plant"] for r in result["rows"]} == {"a", "c"}
    assert_rows("mujoco_table.json", ("plant", "protocol", "controller", "trajectory"),
                result["rows"])
    assert_written(tmp_path, "mujoco_table.json")


def test_servo_bus_timing():
    """The wire times, rounded to 0.1 us as written: recomputed, within 1e-9."""
    rows = json.loads((RESULTS / "servo_bus_timing.json").read_text())["rows"]
    now = timing.table(rows[0]["n_drives"])
    assert len(rows) == len(now)
    for ship, row in zip(rows, now, strict=True):
        assert ship.keys() == row.keys()
        assert all(ship[k] == pytest.approx(row[k], abs=1e-9) for k in row), \
            f"results/servo_bus_timing.json {ship} != {row}: python -m cdpr_ros.hardware.timing"
