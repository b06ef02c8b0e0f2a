"""Robot description and kinematics, against hand-computed expectations."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from cdpr_ros.model.kinematics import (
    cable_force,
    cable_lengths,
    distribute_tensions,
    jacobian,
    sample_feasible,
    static_tensions,
    statically_feasible,
    wrench_feasible,
)
from cdpr_ros.model.robot import RobotDescription, load_robot

A = np.array([[-1.154, -1.404, 3.22], [1.154, -1.404, 3.22], [1.154, 1.404, 3.22],
              [-1.154, 1.404, 3.22]])


def test_default_robot_is_the_papers():
    robot = load_robot()
    np.testing.assert_array_equal(robot.anchors, A)
    assert robot.n_cables == 4
    assert (robot.mass, robot.gravity, robot.tension_min, robot.tension_max) == (1, 9.81, 0, 15)
    assert robot.drum_radius == 0.05


def test_eight_cable_description_loads():
    robot = load_robot("cdpr8")
    assert robot.n_cables == 8
    assert jacobian(robot.anchors, np.array([0.1, 0.0, 1.0])).shape == (8, 3)


FULL = {"anchors": A.tolist(), "mass": 1.0, "tension_min": 0.0, "tension_max": 15.0,
        "max_speed": 2.0, "workspace": {"min": [-1, -1, 0.15], "max": [1, 1, 3]}}


@pytest.mark.parametrize("change, match", [
    ({"anchors": [[0, 0]]}, "anchors"),
    ({"mass": -1}, "mass"),
    ({"mass": "heavy"}, "'mass' must be a number"),
    ({"tension_min": 5, "tension_max": 1}, "tension"),
    ({"colour": "red"}, "unknown keys"),
    ({"workspace": {"min": [1, 1, 1], "max": [0, 0, 0]}}, "below"),
])
def test_bad_descriptions_are_rejected(change, match):
    RobotDescription.from_dict(FULL)  # the base is valid
    with pytest.raises(ValueError, match=match):
        RobotDescription.from_dict({**FULL, **change})


@pytest.mark.parametrize("field", ["anchors", "mass", "tension_min", "tension_max", "max_speed",
                                   "workspace"])
def test_required_fields_have_no_silent_default(field, tmp_path):
    """A robot YAML without a limit is refused, naming the field and the file (issue #11:
    it used to start with 15 N / 1 kg / a [-1, 1]^3 box)."""
    data = {k: v for k, v in FULL.items() if k != field}
    with pytest.raises(ValueError, match=f"missing required field.*'{field}'"):
        RobotDescription.from_dict(data)
    path = tmp_path / "robot_partial.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=f"{path}.*'{field}'"):
        load_robot(path)
    with pytest.raises(TypeError):
        RobotDescription(A)  # type: ignore[call-arg]  # no defaults in Python either


def test_bad_robot_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_robot(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("anchors: [[0, 0, 3]\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_robot(bad)


def test_lengths_and_jacobian_by_hand():
    p = np.array([0.2, -0.3, 1.1])
    for i in range(4):
        d = p - A[i]
        assert cable_lengths(A, p)[i] == pytest.approx(np.sqrt(d @ d))
        np.testing.assert_allclose(jacobian(A, p)[i], d / np.sqrt(d @ d))


def test_batched_kinematics_matches_single():
    rng = np.random.default_rng(0)
    ps = rng.uniform([-1, -1, 0.2], [1, 1, 3], (5, 3))
    np.testing.assert_allclose(jacobian(A, ps), np.stack([jacobian(A, p) for p in ps]))


def test_static_tensions_balance_gravity_within_limits():
    robot = load_robot()
    for p in ([0, 0, 1], [0.5, -0.7, 0.4], [-0.9, 1.1, 2.0]):
        t = static_tensions(robot, np.array(p, dtype=float))
        assert np.all(t >= 0) and np.all(t <= 15)
        force = cable_force(jacobian(A, np.array(p, dtype=float)), t)
        np.testing.assert_allclose(force, [0, 0, 9.81], atol=1e-9)


def test_distribution_is_exact_where_feasible_and_clipped_elsewhere():
    robot = load_robot()
    p = np.array([0.1, 0.2, 1.0])
    wanted = np.array([1.0, -2.0, 12.0])
    t = distribute_tensions(robot, p, wanted)
    np.testing.assert_allclose(cable_force(jacobian(A, p), t), wanted, atol=1e-9)
    huge = distribute_tensions(robot, p, np.array([0, 0, 500.0]))
    assert np.all(huge <= 15)


def test_wrench_feasibility():
    robot = load_robot()
    p = np.array([0.0, 0.0, 1.0])
    assert wrench_feasible(robot, p, np.array([0, 0, 9.81]))
    assert not wrench_feasible(robot, p, np.array([0, 0, 100.0]))  # 4 x 15 N < 100 N
    assert not wrench_feasible(robot, p, np.array([0, 0, -20.0]))  # cables cannot push


def test_closed_form_static_feasibility_agrees_with_lp():
    robot = load_robot()
    rng = np.random.default_rng(2)
    pts = rng.uniform(robot.workspace.low, robot.workspace.high, (300, 3))
    fast = statically_feasible(robot, pts)
    lp = [wrench_feasible(robot, q, np.array([0, 0, 9.81])) for q in pts]
    np.testing.assert_array_equal(fast, lp)
    # the top centre of the box cannot be held: cables are nearly horizontal there
    assert not statically_feasible(robot, np.array([0.0, 0.0, 3.07]))


def test_sampled_points_are_inside_the_margin_and_holdable():
    robot = load_robot()
    pts = sample_feasible(robot, np.random.default_rng(0), 500, margin=0.05)
    assert pts.shape == (500, 3)
    assert np.all(pts >= robot.workspace.low + 0.05) and np.all(pts <= robot.workspace.high - 0.05)
    assert np.all(statically_feasible(robot, pts))
    again = sample_feasible(robot, np.random.default_rng(0), 500, margin=0.05)
    np.testing.assert_array_equal(pts, again)  # a function of the generator's state only


def test_target_box_is_the_workspace_unless_given():
    robot = load_robot()
    assert robot.target_bounds is not None  # the paper's target box, from the YAML
    np.testing.assert_array_equal(robot.target_box.low, robot.target_bounds.low)
    plain = RobotDescription(A, mass=1.0, tension_min=0.0, tension_max=15.0, max_speed=2.0,
                             workspace=robot.workspace)
    assert plain.target_bounds is None and plain.target_box is plain.workspace
    assert plain.to_dict()["target_bounds"] == plain.to_dict()["workspace"]
