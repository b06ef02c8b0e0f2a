"""The evaluation on the MuJoCo plant: both protocols, the body log (tilt, slack, turn-over),
``cdpr-eval ... --plant mujoco [--mujoco-model]`` and its one-line errors, the MuJoCo table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_mujoco_mjcf import mapping_for, simple_spec

from cdpr_ros.cli.eval import main as eval_main
from cdpr_ros.evaluation.mujoco_table import CASES, failure, mujoco_table
from cdpr_ros.evaluation.protocols import PlantTask, plant_for, run_timed, run_waypoints
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.robot import load_robot
from cdpr_ros.provenance import entry_for, render
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.rl.task import TaskConfig

ROBOT = load_robot()
BOX = load_robot("cdpr4_box")


def test_pid_tracks_the_circle_on_the_point_model_as_in_the_fine_plant():
    """Timed PID circle at 10 Hz on MuJoCo's point mass: 0.49 mm RMS, and the path the fine
    plant gives within 1 um (the two integrators agree to 0.0001 mm open loop over 12 s)."""
    circle = make_timed("circle", period=10.0)
    mj = run_timed(make_controller("pid", ROBOT, 0.1), ROBOT, circle, 0.1, "mujoco")
    fine = run_timed(make_controller("pid", ROBOT, 0.1), ROBOT, circle, 0.1, "fine")
    assert mj.rms <= 0.5e-3
    assert np.max(np.abs(mj.positions - fine.positions)) < 1e-6
    body = mj.summary()
    assert body["periods"] == len(mj.times) - 1 == 140
    assert body["tilt_max_deg"] < 1e-6 and body["slack_periods"] == 0
    assert not body["turned_over"] and body["diverged_at_s"] is None
    assert "tilt_max_deg" not in fine.summary()  # the point-mass rows stay as they were


def test_the_box_tilts_and_a_latency_costs_tracking():
    """On the corner-attached box the point-mass tensions tilt it (degrees, logged per
    period); a fixed 20 ms latency and a random one both run on mujoco, and cost tracking."""
    circle = make_timed("circle", period=4.0)
    box = run_timed(make_controller("pid", BOX, 0.1), BOX, circle, 0.1, "mujoco")
    assert box.summary()["tilt_max_deg"] > 10.0
    rms = [run_timed(make_controller("pid", ROBOT, 0.1), ROBOT, circle, 0.1, "mujoco",
                     **kw).rms for kw in ({}, {"latency": 0.02}, {"max_latency": 0.04})]
    assert rms[0] < rms[1] and rms[0] < rms[2]
    with pytest.raises(ValueError, match="not both"):
        run_timed(make_controller("pid", ROBOT, 0.1), ROBOT, circle, 0.1, "mujoco",
                  latency=0.01, max_latency=0.01)


def test_waypoint_protocol_on_mujoco_matches_the_fine_plant_on_the_point_model():
    """PlantTask runs the paper's protocol: on the point model the same waypoint errors as the
    fine plant's task (no step leaves the workspace, so undoing one plays no part)."""
    pts = waypoints("circle")
    config = TaskConfig(dt=0.1)
    task = PlantTask(plant_for(ROBOT, "mujoco"), ROBOT, config)
    mj = run_waypoints(make_controller("pid", ROBOT, 0.1), ROBOT, pts, config, task=task)
    fine = run_waypoints(make_controller("pid", ROBOT, 0.1), ROBOT, pts, config)
    assert mj.steps == fine.steps and mj.reached == fine.reached
    np.testing.assert_allclose(mj.errors, fine.errors, atol=1e-6)
    assert mj.body["periods"] == mj.steps


def test_failure_names_what_happened_with_its_number():
    assert failure({"turned_over": False, "diverged_at_s": None}) is None
    assert failure({"turned_over": True, "tilt_max_deg": 171.4, "diverged_at_s": None}) == \
        "turned over (171 deg)"
    assert failure({"turned_over": True, "tilt_max_deg": 95.0, "diverged_at_s": 8.8}) == \
        "lost at 8.8 s, turned over (95 deg)"


def _table(tmp_path, *args: str) -> dict:
    rc = eval_main(["table", "--controllers", "pid", "--trajectories", "circle", "--protocol",
                    "timed", "--no-plots", "--out", str(tmp_path), *args])
    assert rc == 0
    return json.loads((tmp_path / "timed_table.json").read_text())


def test_cli_table_on_mujoco_the_box_and_a_users_model(tmp_path, capsys):
    point = _table(tmp_path / "point", "--plant", "mujoco")
    assert point["mode"] == "mujoco" and point["rows"][0]["rms_m"] <= 0.5e-3
    box = _table(tmp_path / "box", "--plant", "mujoco", "--robot", "cdpr4_box")
    assert box["rows"][0]["tilt_max_deg"] > 10.0  # --robot after the command: the box
    mapping = mapping_for(tmp_path, simple_spec(ROBOT), tension_per_ctrl=2.0)
    own = _table(tmp_path / "own", "--plant", "mujoco", "--mujoco-model", str(mapping))
    assert own["rows"][0]["rms_m"] == pytest.approx(point["rows"][0]["rms_m"], abs=2e-5)
    capsys.readouterr()


@pytest.mark.parametrize(("args", "error"), [
    (["--plant", "bullet"], "--plant must be one of paper, fine, paper_exact, mujoco, got "
                            "'bullet'"),
    (["--plant", "fine", "--mujoco-model", "m.yaml"], "--mujoco-model m.yaml needs --plant "
                                                       "mujoco, not fine"),
    (["--plant", "mujoco", "--mujoco-model", "none.yaml"], "--mujoco-model: no such file: "
                                                           "none.yaml"),
])
def test_a_bad_plant_or_model_is_one_line(tmp_path, capsys, args, error):
    rc = eval_main(["table", "--controllers", "pid", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert rc == 2 and err == f"cdpr-eval: {error}\n"
    assert not list(tmp_path.iterdir())  # refused before anything ran


def test_a_model_the_robot_disagrees_with_is_one_line(tmp_path, capsys):
    bad = mapping_for(tmp_path, simple_spec(ROBOT), cables=[{"tendon": "cable0",
                                                             "actuator": "motor0"}])
    rc = eval_main(["tracking", "--plant", "mujoco", "--mujoco-model", str(bad),
                    "--controllers", "pid", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("cdpr-eval: ")
    assert "cable" in err
    # metrics writes the manifest's metrics (point-mass plants): no mujoco there
    assert eval_main(["metrics", "--plant", "mujoco", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "manifest" in err


def test_mujoco_table_writes_what_its_registry_entry_says(tmp_path):
    result = mujoco_table(tmp_path, ["pid"], cases=(CASES[0], CASES[3]),
                          trajectories=("circle",), protocols=("timed",))
    assert [(r["plant"], r["protocol"]) for r in result["rows"]] == [("a", "timed"),
                                                                      ("d", "timed")]
    data = json.loads((tmp_path / "mujoco_table.json").read_text())
    entry = entry_for("mujoco_table.json")
    assert data.keys() == entry.keys
    markdown = entry.markdown_function()
    assert markdown is not None
    text = (tmp_path / "mujoco_table.md").read_text()
    assert text == render(markdown, data)
    assert "(d) (c) + mass +20 %, 20 ms latency: timed tracking" in text
