"""Evaluation protocols, PID tuning and the cdpr-eval command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _bars import TIMED_TRACKING_M, WAYPOINT_REACHED_RMS_M

from cdpr_ros.cli.eval import main as eval_main
from cdpr_ros.control import PIDController, PIDGains
from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.robot import load_robot
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.rl.task import TaskConfig

ROBOT = load_robot()


class Hold:
    """Holds static tensions at the start: a controller that never moves."""

    name = "hold"

    def __init__(self, point):
        self.t = static_tensions(ROBOT, np.asarray(point))

    def reset(self):
        pass

    def compute(self, state, setpoint, dt):
        return self.t


def test_waypoint_protocol_scores_like_the_paper():
    """A controller that never moves: each error is the distance from waypoint 0, 32 steps each,
    RMS over [0, e1, ..., eK]."""
    pts = waypoints("circle")
    res = run_waypoints(Hold(pts[0]), ROBOT, pts, TaskConfig())
    want = np.concatenate([[0.0], np.linalg.norm(pts[1:] - pts[0], axis=1)])
    np.testing.assert_allclose(res.errors, want, atol=1e-9)
    assert res.rms == pytest.approx(np.sqrt(np.mean(want**2)))
    # 32 steps for each of waypoints 1..18; the circle's last waypoint is its first, so the
    # robot that never moved is there, and the task ends that waypoint after one step
    assert res.reached == 1
    assert res.steps == 18 * 32 + 1
    assert res.sim_time_s == pytest.approx(18 * 3.2 + 0.1)


def test_waypoint_protocol_stops_at_tolerance_and_keeps_velocity():
    """Deterministic: these gains reach all 19 waypoints in 77 steps (10.8 mm RMS), so each
    error is within the tolerance box and the RMS within what reaching every one allows."""
    pts = waypoints("circle")
    res = run_waypoints(PIDController(ROBOT, PIDGains(kp=60, ki=1, kd=13)), ROBOT, pts)
    assert res.reached == len(pts) - 1
    assert res.steps < 19 * 32  # waypoints end early when reached
    assert res.rms <= WAYPOINT_REACHED_RMS_M and res.max <= WAYPOINT_REACHED_RMS_M


def test_timed_tracking_metrics():
    traj = make_timed("circle", period=10.0)
    res = run_timed(Hold(traj.start), ROBOT, traj, dt=0.1)
    assert len(res.times) == 141  # 12 s of trajectory + 2 s settle at 10 Hz, both ends
    errors = np.linalg.norm(res.positions - res.references, axis=1)
    assert res.rms == pytest.approx(np.sqrt(np.mean(errors**2)))
    assert res.time_to_complete_s is not None  # the circle ends where it starts
    good = run_timed(PIDController(ROBOT, PIDGains(kp=60, ki=1, kd=13)), ROBOT, traj, dt=0.1)
    assert good.rms < TIMED_TRACKING_M < res.rms  # PID: 0.53 mm; holding still: 0.60 m


def test_time_budget_is_in_seconds():
    traj = make_timed("hold", goal=np.array([0, 0, 1.0]), period=1.0)
    for dt in (0.05, 0.2):
        assert run_timed(Hold([0, 0, 1.0]), ROBOT, traj, dt=dt, budget_s=4.0).times[-1] == 4.0


def test_cdpr_eval_writes_tables_and_plots(tmp_path):
    gains = tmp_path / "gains.yaml"
    gains.write_text("gains:\n  0.1: {kp: 60.0, ki: 1.0, kd: 13.0}\n")
    code = eval_main(["table", "--controllers", "pid", "--gains", str(gains), "--out",
                      str(tmp_path)])
    assert code == 0
    for protocol in ("waypoint", "timed"):
        table = json.loads((tmp_path / f"{protocol}_table.json").read_text())
        assert table["protocol"] == protocol and table["dt"] == 0.1
        assert [r["trajectory"] for r in table["rows"]] == ["circle", "spiral1", "spiral2"]
        # the bars of the problem (deterministic; measured: waypoint 10.8 / 7.5 / 8.8 mm with
        # every waypoint reached, timed 0.53 / 0.91 / 0.72 mm)
        if protocol == "waypoint":
            assert all(r["reached"] == r["waypoints"] for r in table["rows"]), table["rows"]
            assert all(r["rms_m"] <= WAYPOINT_REACHED_RMS_M for r in table["rows"])
        else:
            assert all(r["rms_m"] <= TIMED_TRACKING_M for r in table["rows"]), table["rows"]
        assert (tmp_path / f"{protocol}_table.md").read_text().count("| pid |") == 3
        assert (tmp_path / f"{protocol}_circle.png").stat().st_size > 10_000


def test_cdpr_eval_reports_missing_gains(tmp_path, capsys):
    code = eval_main(["table", "--gains", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)])
    assert code == 2
    assert "not found" in capsys.readouterr().err


def test_tuning_improves_on_its_start():
    from cdpr_ros.evaluation.tuning import tune, tuning_cost

    start = PIDGains(kp=10.0, ki=3.0, kd=4.0)
    gains, cost = tune("pid", ROBOT, 0.1, start=start, max_evals=12)
    assert cost < tuning_cost(ROBOT, start, 0.1)


def test_model_based_is_a_default_controller_with_its_gains_per_dt():
    """`cdpr-eval all` runs model_based beside pid and the policies, and each dt of the sweep
    gets its own row of config/model_based_gains.yaml."""
    import yaml

    from cdpr_ros.control.model_based import ModelBasedController
    from cdpr_ros.evaluation.experiments import SWEEP_DTS, available_controllers
    from cdpr_ros.evaluation.runs import make_controller
    from cdpr_ros.paths import config_dir

    names = available_controllers()
    assert {"pid", "model_based", "trpo", "ppo_track"} <= set(names)
    assert available_controllers(["pid"]) == ["pid"]
    table = yaml.safe_load((config_dir() / "model_based_gains.yaml").read_text())["gains"]
    for dt in SWEEP_DTS:
        ctrl = make_controller("model_based", ROBOT, dt)
        assert isinstance(ctrl, ModelBasedController)
        assert (ctrl.gains.kp, ctrl.gains.kd, ctrl.gains.ki) == (
            table[dt]["kp"], table[dt]["kd"], table[dt]["ki"])


def test_sweep_and_robustness_rows_carry_their_plant(tmp_path):
    """Both run the fine and the paper plant whatever --mode says, one row per plant."""
    from cdpr_ros.evaluation.experiments import dt_sweep, robustness
    from cdpr_ros.model.dynamics import Realism

    sweep = dt_sweep(tmp_path, ["pid", "model_based"], "paper", dts=(0.5,))
    assert sweep["plants"] == ["fine", "paper"]
    keys = [(r["plant"], r["protocol"], r["controller"]) for r in sweep["rows"]]
    assert keys == [(plant, protocol, name) for plant in ("fine", "paper")
                    for protocol in ("waypoint", "timed") for name in ("pid", "model_based")]
    by_key = {(r["plant"], r["protocol"], r["controller"]): r["rms_m"] for r in sweep["rows"]}
    assert by_key["fine", "timed", "pid"] != by_key["paper", "timed", "pid"]
    saved = json.loads((tmp_path / "dt_sweep.json").read_text())
    assert {k: v for k, v in saved.items() if k != "provenance"} == sweep
    assert (tmp_path / "dt_sweep.png").stat().st_size > 10_000

    conditions = {"nominal": Realism(), "mass +20 %": Realism(mass_error=0.2)}
    table = robustness(tmp_path, ["pid"], "fine", trajectories=("circle",),
                       conditions=conditions)
    assert [(r["plant"], r["condition"]) for r in table["rows"]] == [
        (plant, c) for plant in ("fine", "paper") for c in conditions]
    assert json.loads((tmp_path / "robustness.json").read_text())["rows"] == table["rows"]
    md = (tmp_path / "robustness.md").read_text()
    assert "| plant | condition |" in md and "| paper | mass +20 % | pid |" in md


def test_all_skips_paper_table_without_the_authors_models(tmp_path):
    from cdpr_ros.cli.eval import paper_table_plan

    folder, line = paper_table_plan({})
    assert folder is None
    assert "paper-table skipped" in line and "CDPR_AUTHORS_MODELS is not set" in line
    assert paper_table_plan({"CDPR_AUTHORS_MODELS": str(tmp_path)})[0] == tmp_path
    with pytest.raises(FileNotFoundError, match="CDPR_AUTHORS_MODELS"):
        paper_table_plan({"CDPR_AUTHORS_MODELS": str(tmp_path / "missing")})
