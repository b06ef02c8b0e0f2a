"""The tuned gains files: written by save_gains, read by load_gains (nearest dt); the tables
re-tuned for the paper plant and the tuner's objectives."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from cdpr_ros.control.gains import (
    GAIN_TYPES,
    default_gains_file,
    load_gains,
    load_table,
    save_gains,
)
from cdpr_ros.control.pid import PIDGains


def test_round_trip_merges_and_rounds(tmp_path):
    path = tmp_path / "gains.yaml"
    first = PIDGains(kp=63.151234, ki=5.21429, kd=11.73081, gravity_ff=False,
                     mapping="transpose", accel_ff=False, i_limit=7.5)
    save_gains(path, {0.1: (first, 0.0123456789)}, "fine")
    save_gains(path, {0.02: (PIDGains(kp=1.0, ki=2.0, kd=3.0), 0.5)}, "paper")  # merged in
    data = yaml.safe_load(path.read_text())
    assert list(data["gains"]) == [0.02, 0.1]  # sorted by dt
    assert data["gains"][0.1]["tuning_cost_m"] == 0.012346
    assert data["mode"] == "paper" and "cdpr-eval tune" in data["note"]
    assert load_gains(path, 0.1) == PIDGains(kp=63.1512, ki=5.2143, kd=11.7308,
                                              gravity_ff=False, mapping="transpose",
                                              accel_ff=False, i_limit=7.5)
    assert load_gains(path, 0.02) == PIDGains(kp=1.0, ki=2.0, kd=3.0)


def test_nearest_tuned_period(tmp_path):
    path = tmp_path / "gains.yaml"
    save_gains(path, {dt: (PIDGains(kp=dt * 100), 0.0) for dt in (0.02, 0.1, 0.5)}, "fine")
    assert load_gains(path, 0.001).kp == pytest.approx(2.0)
    assert load_gains(path, 0.07).kp == pytest.approx(10.0)
    assert load_gains(path, 0.29).kp == pytest.approx(10.0)
    assert load_gains(path, 0.31).kp == pytest.approx(50.0)
    assert load_gains(path, 5.0).kp == pytest.approx(50.0)


def test_the_shipped_table():
    shipped = yaml.safe_load(default_gains_file().read_text())["gains"]
    for dt, entry in shipped.items():
        gains = load_gains(None, dt)
        assert (gains.kp, gains.ki, gains.kd) == (entry["kp"], entry["ki"], entry["kd"])


@pytest.mark.parametrize("text, match", [
    ("gains: [unclosed", "not valid YAML"),
    ("- just\n- a list\n", "expected a mapping"),
    ("mode: fine\n", "no 'gains' table"),
    ("gains: {}\n", "no 'gains' table"),
    ("gains: {fast: {kp: 1.0}}\n", "control periods"),
    ("gains: {0.1: 12.0}\n", "must be a mapping"),
    ("gains: {0.1: {kp: 1.0, colour: red}}\n", "colour"),
    ("gains: {0.1: {kp: -1.0}}\n", "kp must be finite"),
    ("gains: {0.1: {mapping: sideways}}\n", "mapping"),
])
def test_bad_files_are_refused_naming_the_file(tmp_path, text, match):
    path = tmp_path / "bad_gains.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_gains(path, 0.1)
    assert str(path) in str(info.value)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_gains(tmp_path / "nope.yaml", 0.1)


def test_save_refuses_to_merge_into_a_bad_file(tmp_path):
    path = tmp_path / "bad_gains.yaml"
    for text in ("gains: [unclosed", "- a list\n", "gains: [1, 2]\n"):
        path.write_text(text)
        with pytest.raises(ValueError) as info:
            save_gains(path, {0.1: (PIDGains(), 0.0)}, "fine")
        assert str(path) in str(info.value)
        assert path.read_text() == text  # left as it was


# ------------------------------------------- the tables re-tuned for the paper plant (Table 1)
@pytest.mark.parametrize("kind", ["pid", "model_based"])
def test_the_paper_plant_tables(kind):
    """config/<kind>_gains_paper.yaml: dt = 0.1 s only, tuned in the paper plant for the
    waypoint protocol; its entry loads as the kind's gains, differs from the fine plant's
    table, and its tuning cost is what the tuning set gives with those gains."""
    from cdpr_ros.evaluation.experiments import paper_gains_file
    from cdpr_ros.evaluation.tuning import tuning_cost
    from cdpr_ros.model.robot import load_robot

    path = paper_gains_file(kind)
    assert path == default_gains_file(kind).with_name(f"{kind}_gains_paper.yaml")
    data = yaml.safe_load(path.read_text())
    assert list(data["gains"]) == [0.1]
    assert data["mode"] == "paper" and data["objective"] == "waypoint"
    entry = data["gains"][0.1]
    gains = load_table(GAIN_TYPES[kind], path, 0.1)
    assert dataclasses.asdict(gains) == {k: v for k, v in entry.items() if k != "tuning_cost_m"}
    assert gains != load_table(GAIN_TYPES[kind], None, 0.1)
    cost = tuning_cost(load_robot(), gains, 0.1, "paper", objective="waypoint")
    assert cost == pytest.approx(entry["tuning_cost_m"], abs=1e-6)


def test_waypoint_objective_leaves_out_timed_tracking():
    """tuning_cost sums the waypoint protocol on the tuning ring and hops and timed tracking
    of the ring's circle; the 'waypoint' objective (for Table 1) the first two only, and
    tune() minimises the objective it is given."""
    from cdpr_ros.control.pid import PIDController
    from cdpr_ros.evaluation.protocols import run_timed
    from cdpr_ros.evaluation.tuning import (
        TUNING_CENTRE,
        TUNING_RADIUS,
        tune,
        tuning_cost,
    )
    from cdpr_ros.model.robot import load_robot
    from cdpr_ros.reference.trajectories import make_timed

    robot = load_robot()
    gains = load_gains(None, 0.1)
    both = tuning_cost(robot, gains, 0.1, "paper")
    waypoint = tuning_cost(robot, gains, 0.1, "paper", objective="waypoint")
    circle = make_timed("circle", period=8.0, centre=TUNING_CENTRE, radius=TUNING_RADIUS)
    timed = run_timed(PIDController(robot, gains), robot, circle, 0.1, "paper").rms
    assert timed > 1e-4
    assert both == pytest.approx(waypoint + timed, rel=1e-12)
    tuned, cost = tune("pid", robot, 0.1, "paper", max_evals=6, objective="waypoint")
    assert cost == pytest.approx(tuning_cost(robot, tuned, 0.1, "paper", objective="waypoint"),
                                 rel=1e-12)
    with pytest.raises(ValueError, match="objective"):
        tuning_cost(robot, gains, 0.1, objective="timed")
    with pytest.raises(ValueError, match="objective"):
        tune("pid", robot, 0.1, objective="timed")


@pytest.mark.parametrize("kind", ["pid", "model_based"])
def test_paper_gains_files_name_the_command_that_made_them(kind):
    """config/<kind>_gains_paper.yaml says which `cdpr-eval tune` wrote it; that command line
    parses to the paper plant, the waypoint objective and the fine table as the start."""
    import shlex

    from cdpr_ros.cli.eval import build_parser
    from cdpr_ros.paths import config_dir

    data = yaml.safe_load((config_dir() / f"{kind}_gains_paper.yaml").read_text())
    argv = shlex.split(data["command"])
    assert argv[:2] == ["cdpr-eval", "tune"]
    args = build_parser().parse_args(argv[1:])
    assert (args.controller, args.dt, args.mode) == (kind, [0.1], "paper")
    assert (args.objective, args.start, args.restarts) == ("waypoint", "table", 20)
    assert data["objective"] == "waypoint" and data["mode"] == "paper"
