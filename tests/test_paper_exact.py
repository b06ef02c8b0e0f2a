"""The paper-exact plant, the authors' evaluation order, their published models and the
``cdpr-eval foreign`` command.

Steps are checked against the formulas of REFERENCE.md written out here (anchors, unit
vectors, explicit Euler, float32 storage), not against the module's own functions. The
authors' models are not shipped: the Table 1 test reads them from ``$CDPR_AUTHORS_MODELS``
(default ``/tmp/authors``, or ``../shared/authors`` beside the checkout) and skips without them.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdpr_ros.cli.eval import main as eval_main
from cdpr_ros.control import PIDController, PIDGains
from cdpr_ros.evaluation.protocols import (
    HOVER_STEPS,
    run_hover_test,
    run_in_authors_order,
    run_waypoints,
)
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.reference.trajectories import waypoints
from cdpr_ros.rl.task import CDPRTask, TaskConfig

ROBOT = load_robot()
ANCHORS = np.array([[-1.154, -1.404, 3.220], [1.154, -1.404, 3.220],
                    [1.154, 1.404, 3.220], [-1.154, 1.404, 3.220]])
DT = 0.1
TENSIONS = np.array([3.0, 5.0, 7.0, 9.0])
REPO = Path(__file__).resolve().parents[1]


def euler_by_hand(p, v, t, jacobian_at):
    """REFERENCE.md: a = -J^T t / m + (0, 0, -g) with J rows (c - a_i) / |c - a_i| at
    ``jacobian_at``; p' = p + dt v; v' = clip(v + dt a, -2, 2); m = 1 kg."""
    rows = [(jacobian_at - a) / np.linalg.norm(jacobian_at - a) for a in ANCHORS]
    acc = -np.array(rows).T @ t + np.array([0.0, 0.0, -9.81])
    return p + DT * v, np.clip(v + DT * acc, -2.0, 2.0)


def f32(x):
    return np.asarray(x).astype(np.float32).astype(np.float64)


def test_robot_is_the_papers():
    np.testing.assert_array_equal(ROBOT.anchors, ANCHORS)
    assert ROBOT.mass == 1.0 and ROBOT.max_speed == 2.0


def test_first_step_uses_the_leftover_jacobian_then_the_current_one():
    """After a reset with keep_jacobian the first step evaluates J where the last step ended
    (unrounded); the next step evaluates J at the position that first step computed. Every
    stored state is its float32 round-trip."""
    plant = Plant(ROBOT, 1, "paper_exact")
    p0, v0 = np.array([0.1, -0.2, 1.0]), np.array([0.3, -0.1, 0.2])
    plant.reset(p0[None], v0[None])
    plant.step(TENSIONS[None], DT)
    p1, v1 = euler_by_hand(p0, v0, TENSIONS, jacobian_at=p0)
    np.testing.assert_array_equal(plant.jacobian_position[0], p1)  # float64, as computed
    np.testing.assert_allclose(plant.position[0], f32(p1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.velocity[0], f32(v1), rtol=0, atol=1e-15)
    for x in (plant.position, plant.velocity):
        np.testing.assert_array_equal(x, f32(x))

    # a new start state, as the authors' follow_trajectory sets one: J stays at p1
    start = np.array([0.5, 0.0, 1.0])
    plant.reset(start[None], np.zeros((1, 3)), keep_jacobian=True)
    np.testing.assert_array_equal(plant.jacobian_position[0], p1)
    plant.step(TENSIONS[None], DT)
    p2, v2 = euler_by_hand(start, np.zeros(3), TENSIONS, jacobian_at=p1)
    np.testing.assert_allclose(plant.velocity[0], f32(v2), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(plant.jacobian_position[0], p2)
    _, v2_here = euler_by_hand(start, np.zeros(3), TENSIONS, jacobian_at=start)
    assert np.abs(v2_here - v2).max() > 1e-3  # J at the start would be another step

    # the next step: J at the position just computed (p2 unrounded), from the stored state
    stored_p, stored_v = plant.position[0].copy(), plant.velocity[0].copy()
    plant.step(TENSIONS[None], DT)
    p3, v3 = euler_by_hand(stored_p, stored_v, TENSIONS, jacobian_at=p2)
    np.testing.assert_allclose(plant.position[0], f32(p3), rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.velocity[0], f32(v3), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(plant.jacobian_position[0], p3)


def test_paper_mode_has_neither():
    """The step-exact ``paper`` mode: J at the current position, float64 state."""
    plant = Plant(ROBOT, 1, "paper")
    p0, v0 = np.array([0.1, -0.2, 1.0]), np.array([0.3, -0.1, 0.2])
    plant.reset(p0[None], v0[None])
    plant.step(TENSIONS[None], DT)
    start = np.array([0.5, 0.0, 1.0])
    plant.reset(start[None], np.zeros((1, 3)), keep_jacobian=True)
    plant.step(TENSIONS[None], DT)
    p, v = euler_by_hand(start, np.zeros(3), TENSIONS, jacobian_at=start)
    np.testing.assert_allclose(plant.velocity[0], v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.position[0], p, rtol=0, atol=1e-15)
    assert not np.array_equal(plant.velocity, f32(plant.velocity))


def test_task_keeps_the_jacobian_on_set_state_and_moves_it_on_reset():
    task = CDPRTask(ROBOT, TaskConfig(mode="paper_exact"), n=1, seed=0)
    task.set_state(np.array([[0.1, -0.2, 1.0]]), target=np.array([[0.3, 0.0, 1.2]]))
    task.step_tensions(TENSIONS[None])
    left = task.plant.jacobian_position.copy()
    task.set_state(np.array([[0.5, 0.0, 1.0]]), target=np.array([[0.4, 0.0, 1.0]]))
    np.testing.assert_array_equal(task.plant.jacobian_position, left)
    # the target is float64 until a step has stored the state as float32, then float32
    np.testing.assert_array_equal(task.target, [[0.4, 0.0, 1.0]])
    task.step_tensions(TENSIONS[None])
    np.testing.assert_array_equal(task.target, f32([[0.4, 0.0, 1.0]]))
    task.set_target(np.array([[0.3, 0.1, 1.1]]))
    np.testing.assert_array_equal(task.target, f32([[0.3, 0.1, 1.1]]))
    task.reset()  # the authors' reset: a float32 state, J at its position
    np.testing.assert_array_equal(task.plant.jacobian_position, task.plant.position)
    np.testing.assert_array_equal(task.plant.position, f32(task.plant.position))


@pytest.mark.parametrize("mode", ["paper_exact", "paper"])
def test_reaching_the_target_while_leaving_the_bounds(mode):
    """One step ends 4 mm past the box's +x face, 1 mm from a target just outside it: the
    authors' env checks the target first, so paper_exact counts it reached and keeps the
    step; the other modes count it out of bounds and undo it."""
    high_x = ROBOT.workspace.high[0]
    start = np.array([[high_x - 0.01, 0.0, 1.0]])
    target = np.array([[high_x + 0.005, 0.0, 1.0]])
    task = CDPRTask(ROBOT, TaskConfig(mode=mode), n=1, seed=0)
    task.set_state(start, np.array([[0.14, 0.0, 0.0]]), target=target)
    _, reward, terminated, truncated, reached, out = task.step_tensions(TENSIONS[None])
    assert terminated[0] and not truncated[0]
    if mode == "paper_exact":
        assert reached[0] and not out[0] and reward[0] > 9000
        assert task.plant.position[0, 0] == pytest.approx(high_x + 0.004, abs=1e-6)
    else:
        assert out[0] and not reached[0] and reward[0] < 100
        np.testing.assert_array_equal(task.plant.position, start)


class Recording:
    """A PID that records what it was asked."""

    name = "recording"

    def __init__(self):
        self.pid = PIDController(ROBOT, PIDGains(kp=60.0, ki=1.0, kd=13.0))
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def reset(self):
        self.pid.reset()

    def compute(self, state, setpoint, dt):
        self.calls.append((np.array(state.position), np.array(state.velocity),
                           np.array(setpoint.position)))
        return self.pid.compute(state, setpoint, dt)


def test_hover_test_is_the_authors():
    """499 steps towards (0, 0, 2); the command after the first termination is computed from
    an all-zero state and target; the run leaves the Jacobian where it ended."""
    task = CDPRTask(ROBOT, TaskConfig(mode="paper_exact"), n=1, seed=0)
    ctrl = Recording()
    first = run_hover_test(ctrl, task)
    assert len(ctrl.calls) == HOVER_STEPS and 1 < first < HOVER_STEPS
    np.testing.assert_array_equal(ctrl.calls[0][0], [0.0, 0.0, 1.0])
    for k, (p, v, target) in enumerate(ctrl.calls):
        zero = k == first
        assert (not p.any() and not v.any() and not target.any()) == zero, k
        if not zero:
            np.testing.assert_array_equal(target, [0.0, 0.0, 2.0])
    assert np.abs(task.plant.jacobian_position[0] - [0.0, 0.0, 2.0]).max() < 0.05


def test_authors_order_carries_the_jacobian_from_run_to_run():
    """run_in_authors_order = hover test, then each trajectory on the same task; the second
    trajectory's first step uses the Jacobian of where the first ended, so it differs from a
    run on a plant that never moved."""
    config = TaskConfig(mode="paper_exact")
    circle, spiral = waypoints("circle", 8), waypoints("spiral1", 12)
    ordered = run_in_authors_order(Recording(), ROBOT, {"circle": circle, "spiral1": spiral},
                                   config)
    task = CDPRTask(ROBOT, config, n=1, seed=0)
    ctrl = Recording()
    run_hover_test(ctrl, task)
    first = run_waypoints(ctrl, ROBOT, circle, config, task=task)
    second = run_waypoints(ctrl, ROBOT, spiral, config, task=task)
    np.testing.assert_array_equal(ordered["circle"].errors, first.errors)
    np.testing.assert_array_equal(ordered["spiral1"].errors, second.errors)
    alone = run_waypoints(Recording(), ROBOT, spiral, config)
    # at rest, the first step moves nothing; its velocity (J's doing) shows in the second
    np.testing.assert_array_equal(alone.positions[:2], second.positions[:2])
    assert np.abs(alone.positions[2] - second.positions[2]).max() > 1e-5


# ----------------------------------------------------------------- the authors' models
def _authors_dir() -> Path | None:
    env = os.environ.get("CDPR_AUTHORS_MODELS")
    candidates = [Path(env)] if env else [Path("/tmp/authors"), REPO.parent / "shared" / "authors"]
    return next((c for c in candidates if (c / "trpo_cdpr4_model.zip").is_file()), None)


def test_authors_models_reproduce_table_1(tmp_path):
    """The authors' published models, run in the paper-exact plant in their order with the
    paper's point counts, give what their notebook printed (within 1 um) and so Table 1 of the
    paper (rounded to 0.1 mm: within 0.05 mm)."""
    from cdpr_ros.evaluation.experiments import AUTHORS_MODELS, paper_exact_table

    folder = _authors_dir()
    if folder is None:
        pytest.skip("the authors' models are not here: set CDPR_AUTHORS_MODELS to a folder "
                    "with the files of notebooks/models/ of github.com/damurka5/RL_CDPR "
                    "(trpo_cdpr4_model.zip, ppo_cdpr4_model_3m_timesteps.zip or its folder)")
    table = paper_exact_table(tmp_path, folder, [])
    found = [name for name, m in table["models"].items() if m["found"]]
    assert "authors_trpo" in found
    assert {r["controller"] for r in table["rows"]} == set(found)
    for row in table["rows"]:
        model = AUTHORS_MODELS[row["controller"]]
        assert row["spiral_points"] == (None if row["trajectory"] == "circle"
                                        else model.spiral_points)
        assert row["rms_m"] == pytest.approx(row["notebook_rms_m"], abs=1e-6), row
        assert abs(row["rms_m"] - row["paper_rms_m"]) <= 0.05e-3, row
    assert (tmp_path / "paper_exact_table.md").read_text().count("| authors_") == len(
        table["rows"])
    # the shipped results file holds these numbers (its other rows are ours)
    shipped = json.loads((REPO / "results" / "paper_exact_table.json").read_text())
    kept = {(r["controller"], r["trajectory"]): r["rms_m"] for r in shipped["rows"]}
    for row in table["rows"]:
        assert kept[row["controller"], row["trajectory"]] == pytest.approx(row["rms_m"],
                                                                          abs=1e-9)


# ------------------------------------------------------------------- cdpr-eval foreign
def test_foreign_zip_with_declared_spaces(tmp_path):
    """A shipped zip copied away from its manifest is a foreign zip: with its spaces declared
    it scores what the manifest measured for it."""
    zip_path = tmp_path / "someone_elses.zip"
    shutil.copy(policies_dir() / "trpo.zip", zip_path)
    entry = json.loads((policies_dir() / "manifest.json").read_text())["policies"]["trpo"]
    out = tmp_path / "foreign"
    code = eval_main(["foreign", str(zip_path), "--algo", "trpo", "--obs", "9", "--action",
                      "continuous", "--dt", "0.1", "--plant", "fine", "--trajectories",
                      "circle", "--out", str(out)])
    assert code == 0
    table = json.loads(out.with_suffix(".json").read_text())
    assert table["plant"] == "fine" and table["observation"].startswith("9-D")
    (row,) = table["rows"]
    assert row["rms_m"] == pytest.approx(entry["metrics"]["waypoint_circle_rms_m"], abs=1e-6)
    assert "| someone_elses | waypoint | circle |" in out.with_suffix(".md").read_text()


@pytest.mark.parametrize("missing", ["--algo", "--obs", "--action", "--dt", "--plant"])
def test_foreign_needs_every_space_flag(tmp_path, capsys, missing):
    flags = {"--algo": "trpo", "--obs": "9", "--action": "continuous", "--dt": "0.1",
             "--plant": "fine"}
    del flags[missing]
    argv = ["foreign", str(tmp_path / "x.zip")] + [x for kv in flags.items() for x in kv]
    with pytest.raises(SystemExit) as exc:
        eval_main(argv)
    assert exc.value.code == 2
    assert f"required: {missing}" in capsys.readouterr().err


def test_foreign_errors_name_what_is_wrong(tmp_path, capsys):
    base = ["--algo", "ppo_discrete", "--obs", "9", "--dt", "0.1", "--plant", "fine",
            "--trajectories", "circle"]
    zip_path = tmp_path / "discrete.zip"
    shutil.copy(policies_dir() / "ppo_discrete.zip", zip_path)
    assert eval_main(["foreign", str(zip_path), "--action", "discrete", *base]) == 2
    assert "--levels is required with --action discrete" in capsys.readouterr().err
    assert eval_main(["foreign", str(zip_path), "--action", "continuous", *base]) == 2
    err = capsys.readouterr().err
    assert str(zip_path) in err and "continuous action" in err  # the declared space is wrong
    assert eval_main(["foreign", str(tmp_path / "none.zip"), "--action", "discrete",
                      "--levels", "11", *base]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "text.zip").write_text("not a zip")
    assert eval_main(["foreign", str(tmp_path / "text.zip"), "--action", "discrete",
                      "--levels", "11", *base]) == 2
    assert "is not a zip file" in capsys.readouterr().err
    assert eval_main(["foreign", str(zip_path), "--action", "discrete", "--levels", "11",
                      *base]) == 0


def test_paper_table_needs_the_authors_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CDPR_AUTHORS_MODELS", raising=False)
    assert eval_main(["paper-table", "--out", str(tmp_path)]) == 2
    assert "--authors-models is required" in capsys.readouterr().err
    assert eval_main(["paper-table", "--authors-models", str(tmp_path), "--out",
                      str(tmp_path)]) == 2
    assert "none of the authors' models is in" in capsys.readouterr().err


# ------------------------------------------ our tuned controllers, re-tuned for this plant
def test_retuned_rows_read_the_paper_plant_tables():
    """pid_retuned and model_based_retuned: the kind on config/<kind>_gains_paper.yaml (tuned
    in the paper plant); pid and model_based: on their package tables (the fine plant's)."""
    from cdpr_ros.control.gains import GAIN_TYPES, load_table
    from cdpr_ros.evaluation.experiments import RETUNED, paper_gains_file, table_1_controller

    assert RETUNED == {"pid_retuned": "pid", "model_based_retuned": "model_based"}
    for label, kind in RETUNED.items():
        retuned, source = table_1_controller(label, ROBOT)
        assert retuned.gains == load_table(GAIN_TYPES[kind], paper_gains_file(kind), DT)
        assert source == {"file": f"config/{kind}_gains_paper.yaml", "tuned_in": "paper",
                          "objective": "waypoint", "periods_s": [0.1]}
        fine, fine_source = table_1_controller(kind, ROBOT)
        assert fine.gains == load_table(GAIN_TYPES[kind], None, DT) != retuned.gains
        assert fine_source["file"] == f"config/{kind}_gains.yaml"
        assert fine_source["tuned_in"] == "fine"
    assert table_1_controller("trpo", ROBOT)[1] is None


def test_retuned_rows_refuse_a_table_tuned_elsewhere(tmp_path, capsys):
    """A re-tuned row's table must say it was tuned in the paper plant and hold dt = 0.1 s;
    paper-table says so, naming the file, before it runs anything."""
    from cdpr_ros.control.gains import default_gains_file, save_gains

    fine = tmp_path / "fine.yaml"
    fine.write_text(default_gains_file("pid").read_text())
    other_dt = tmp_path / "other_dt.yaml"
    save_gains(other_dt, {0.2: (PIDGains(), 0.0)}, "paper")
    authors = tmp_path / "authors"  # empty: the authors' models would be looked for later
    authors.mkdir()
    base = ["paper-table", "--authors-models", str(authors), "--out", str(tmp_path),
            "--controllers", "pid_retuned", "--retuned-gains"]
    for path, says in ((fine, "tuned in the fine plant"), (other_dt, "no gains for dt = 0.1 s")):
        assert eval_main([*base, f"pid={path}"]) == 2
        err = capsys.readouterr().err
        assert says in err and str(path) in err, err
    assert eval_main([*base, "lqr=x.yaml"]) == 2
    assert "KIND=FILE" in capsys.readouterr().err
    assert not (tmp_path / "paper_exact_table.json").exists()


def test_paper_table_runs_the_retuned_rows_on_their_table(tmp_path):
    """With a stand-in for the authors' TRPO (our trpo.zip under their file name),
    paper_exact_table's pid_retuned rows are the PID on config/pid_gains_paper.yaml in the
    authors' order, its pid rows the PID on config/pid_gains.yaml; the table names each
    tuned row's file."""
    from cdpr_ros.control.gains import default_gains_file, load_gains
    from cdpr_ros.evaluation.experiments import paper_exact_table, paper_gains_file

    authors = tmp_path / "authors"
    authors.mkdir()
    shutil.copy(policies_dir() / "trpo.zip", authors / "trpo_cdpr4_model.zip")
    table = paper_exact_table(tmp_path, authors, ["pid", "pid_retuned"])
    rms = {(r["controller"], r["trajectory"], r["spiral_points"]): r["rms_m"]
           for r in table["rows"]}
    config = TaskConfig(dt=DT, mode="paper_exact")
    for label, path in (("pid_retuned", paper_gains_file("pid")),
                        ("pid", default_gains_file("pid"))):
        alone = run_in_authors_order(PIDController(ROBOT, load_gains(path, DT)), ROBOT,
                                     {"circle": waypoints("circle", 20),
                                      "spiral1": waypoints("spiral1", 60)}, config)
        assert rms[label, "circle", None] == alone["circle"].rms
        assert rms[label, "spiral1", 60] == alone["spiral1"].rms
        assert table["gains"][label]["file"] == f"config/{path.name}"
    assert rms["pid_retuned", "circle", None] != rms["pid", "circle", None]
    notes = (tmp_path / "paper_exact_table.md").read_text()
    assert ("pid_retuned: the gains of config/pid_gains_paper.yaml at dt = 0.1 s (re-tuned for "
            "this plant") in notes


def test_the_shipped_retuned_rows_are_on_the_paper_plant_tables():
    """results/paper_exact_table.json's pid_retuned and model_based_retuned rows came from
    config/<kind>_gains_paper.yaml: their circle (the first run after the hover test) is what
    those gains give in the authors' order."""
    from cdpr_ros.evaluation.experiments import RETUNED, table_1_controller

    shipped = json.loads((REPO / "results" / "paper_exact_table.json").read_text())
    circle = {r["controller"]: r["rms_m"] for r in shipped["rows"]
              if r["trajectory"] == "circle"}
    config = TaskConfig(dt=DT, mode="paper_exact")
    for label, kind in RETUNED.items():
        assert shipped["gains"][label]["file"] == f"config/{kind}_gains_paper.yaml"
        controller = table_1_controller(label, ROBOT)[0]
        alone = run_in_authors_order(controller, ROBOT, {"circle": waypoints("circle", 20)},
                                     config)
        assert circle[label] == pytest.approx(alone["circle"].rms, abs=1e-12), label
