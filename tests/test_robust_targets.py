"""Issue #14's target table: latency in timed tracking, the conditions, the pass marks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cdpr_ros.evaluation.protocols import run_timed
from cdpr_ros.evaluation.robust_targets import TARGETS, Condition, met, robust_targets_table
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import load_robot
from cdpr_ros.reference.trajectories import make_timed


def circle_rms(max_latency: float, seed: int = 0) -> float:
    robot = load_robot()
    result = run_timed(make_controller("pid", robot, 0.1), robot, make_timed("circle", period=4.0),
                       0.1, max_latency=max_latency, seed=seed)
    return float(np.sqrt(np.mean(np.square(result.errors))))


def test_latency_holds_the_previous_command_and_costs_tracking():
    nominal, late, later = circle_rms(0.0), circle_rms(0.03), circle_rms(0.09)
    assert nominal < late < later
    assert circle_rms(0.03) == late  # seeded: the same draws again
    assert circle_rms(0.03, seed=1) != late


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"max_latency": 0.1}, r"max_latency must be in \[0, dt = 0.1 s\)"),
    ({"max_latency": -0.01}, "max_latency must be in"),
    ({"max_latency": 0.01, "mode": "paper"}, "for the fine plant"),
    ({"max_latency": 0.01, "realism": Realism(delay_steps=1)}, "without delay_steps"),
])
def test_bad_latency_is_refused(kwargs, match):
    robot = load_robot()
    with pytest.raises(ValueError, match=match):
        run_timed(make_controller("pid", robot, 0.1), robot, make_timed("circle", period=4.0),
                  0.1, **kwargs)


def test_the_conditions_are_the_issues():
    labels = [c.label for c in TARGETS]
    assert len(labels) == 10 and labels[0] == "nominal, 10 Hz"
    nominal = TARGETS[0]
    assert met(nominal, "circle", 0.003) and not met(nominal, "circle", 0.0031)
    assert met(nominal, "spiral1", 0.005) and not met(nominal, "spiral2", 0.006)
    assert met(TARGETS[1], "spiral1", 1.0) is None  # the target is on the circle only
    assert {c.dt for c in TARGETS} == {0.02, 0.05, 0.1, 0.2, 0.3}


def test_table_rows_carry_condition_target_and_verdict(tmp_path):
    conditions = (Condition("nominal, 10 Hz", 0.003, 0.005),
                  Condition("latency", 0.005, max_latency=0.03),
                  Condition("paper", 0.02, plant="paper"))
    result = robust_targets_table(tmp_path, ["pid", "model_based"], conditions=conditions,
                                  trajectories=("circle",))
    rows = result["rows"]
    assert [(r["condition"], r["controller"]) for r in rows] == [
        (c.label, name) for c in conditions for name in ("pid", "model_based")]
    assert [r["plant"] for r in rows] == ["fine"] * 4 + ["paper"] * 2
    for row in rows:
        assert row["met"] == (row["rms_m"] <= row["target_m"])
    saved = json.loads((tmp_path / "robust_targets.json").read_text())
    assert saved["rows"] == json.loads(json.dumps(rows))
    assert "| latency | fine |" in (tmp_path / "robust_targets.md").read_text()
