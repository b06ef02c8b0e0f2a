"""Forward kinematics (cdpr_ros.model.forward_kinematics): exact on noise-free lengths, warm
and cold; its error under 1 mm length noise and 12-bit encoders within stated bounds (fresh,
and in results/forward_kinematics.json, written by ``python -m bench.fk_accuracy``); clear
errors for bad input."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_ros.model.forward_kinematics import ForwardKinematics, velocity_from_rates
from cdpr_ros.model.kinematics import cable_lengths, jacobian, sample_feasible
from cdpr_ros.model.robot import load_robot

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results" / "forward_kinematics.json"
_spec = importlib.util.spec_from_file_location("fk_accuracy", REPO / "bench" / "fk_accuracy.py")
assert _spec is not None and _spec.loader is not None
fk_accuracy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fk_accuracy)

ROBOT = load_robot("cdpr4")
A = ROBOT.anchors
# Stated bounds (README "State estimator"): position error norm over random feasible positions
# of cdpr4, 1 mm Gaussian noise on each length / 12-bit encoders on the 0.05 m drums.
BOUNDS = {
    "length_noise_1mm": {"rms_m": 2.2e-3, "p95_m": 3.6e-3, "max_m": 10e-3},
    "encoder_12bit": {"rms_m": 50e-6, "p95_m": 80e-6, "max_m": 200e-6},
}
NOISE_FREE = 1e-9  # m


@pytest.fixture(scope="module")
def points() -> np.ndarray:
    return sample_feasible(ROBOT, np.random.default_rng(7), 300)


def test_noise_free_cold_start_is_exact(points):
    fk = ForwardKinematics(A)
    for p in points:
        fk.reset()
        sol = fk.solve(cable_lengths(A, p))
        assert sol.converged
        assert np.linalg.norm(sol.position - p) < NOISE_FREE, p
        assert sol.residual_rms < NOISE_FREE


def test_closed_form_cold_start_alone_is_exact(points):
    """Coplanar exit points (cdpr4): the point below them; 3-D exit points (cdpr8): unique."""
    fk = ForwardKinematics(A)
    err = [np.linalg.norm(fk.cold_start(cable_lengths(A, p)) - p) for p in points]
    assert max(err) < NOISE_FREE
    robot8 = load_robot("cdpr8")
    fk8 = ForwardKinematics(robot8.anchors)
    for p in sample_feasible(robot8, np.random.default_rng(1), 50):
        assert np.linalg.norm(fk8.cold_start(cable_lengths(robot8.anchors, p)) - p) < NOISE_FREE
        fk8.reset()
        assert np.linalg.norm(fk8.solve(cable_lengths(robot8.anchors, p)).position - p) \
            < NOISE_FREE


def test_noise_free_warm_start_follows_a_moving_point():
    """Each solve starts from the previous estimate: a point moving 1 cm per sample (1 m/s at
    100 Hz) is found to 1e-9 m in a few iterations."""
    rng = np.random.default_rng(3)
    fk = ForwardKinematics(A)
    p = np.array([0.0, 0.0, 1.0])
    fk.solve(cable_lengths(A, p))
    for _ in range(300):
        p = np.clip(p + rng.normal(0.0, 0.01, 3), ROBOT.workspace.low + 0.2,
                    ROBOT.workspace.high - 0.5)
        start = fk.last.copy()
        sol = fk.solve(cable_lengths(A, p))
        assert sol.converged and np.linalg.norm(sol.position - p) < NOISE_FREE
        assert sol.iterations <= 5, (start, p)
        np.testing.assert_array_equal(fk.last, sol.position)


def test_far_guesses_converge_to_the_right_point(points):
    rng = np.random.default_rng(4)
    fk = ForwardKinematics(A)
    for p in points:
        guess = rng.uniform(ROBOT.workspace.low, ROBOT.workspace.high)
        sol = fk.solve(cable_lengths(A, p), guess)
        assert sol.converged and np.linalg.norm(sol.position - p) < NOISE_FREE, (p, guess)


def test_agrees_with_scipy_least_squares(points):
    """The same answer as the general solver (the per-call cost that justifies this one is
    the benchmark's: ``timing`` in results/forward_kinematics.json)."""
    fk = ForwardKinematics(A)
    for p in points[:20]:
        lengths = cable_lengths(A, p)
        start = p + 0.01
        baseline = fk_accuracy.scipy_forward_kinematics(A, lengths, start)
        np.testing.assert_allclose(fk.solve(lengths, start).position, baseline, atol=NOISE_FREE)


def test_solution_reports_residual_jacobian_and_dilution():
    fk = ForwardKinematics(A)
    p = np.array([0.3, -0.2, 1.2])
    lengths = cable_lengths(A, p)
    sol = fk.solve(lengths)
    np.testing.assert_allclose(sol.jacobian, jacobian(A, p), atol=1e-12)
    np.testing.assert_allclose(
        sol.dilution, np.sqrt(np.diag(np.linalg.inv(sol.jacobian.T @ sol.jacobian))), rtol=1e-9)
    bad = lengths.copy()
    bad[2] += 0.02  # one cable 2 cm off: the lengths no longer fit the geometry
    fk.reset()
    assert fk.solve(bad).residual_rms > 3e-3
    v = np.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(velocity_from_rates(sol.jacobian, sol.jacobian @ v), v,
                               atol=1e-12)


@pytest.mark.parametrize("case", sorted(BOUNDS))
def test_noisy_error_within_the_stated_bounds(case):
    stats = fk_accuracy.accuracy(ROBOT, 300, seed=1)[case]
    assert stats["converged_share"] == 1.0
    for key, bound in BOUNDS[case].items():
        assert stats[key] <= bound, (case, key, stats[key], bound)


def test_results_file_holds_the_stated_bounds():
    """results/forward_kinematics.json (python -m bench.fk_accuracy) is there, complete, and
    within the same bounds."""
    data = json.loads(RESULTS.read_text())
    acc = data["accuracy"]
    assert set(acc) == {"noise_free_cold", "noise_free_warm", *BOUNDS}
    assert all(row["points"] >= 1000 and row["converged_share"] == 1.0 for row in acc.values())
    for case in ("noise_free_cold", "noise_free_warm"):
        assert acc[case]["max_m"] < NOISE_FREE
    for case, bounds in BOUNDS.items():
        for key, bound in bounds.items():
            assert acc[case][key] <= bound, (case, key)
    assert data["accuracy_cdpr8_noise_free"]["max_m"] < NOISE_FREE
    assert data["encoder"]["quantum_m"] == pytest.approx(2 * np.pi * 0.05 / 4096)
    assert data["timing"]["scipy_over_warm"] > 3


@pytest.mark.parametrize("lengths, match", [
    (np.ones(3), "expected 4 cable lengths, got shape \\(3,\\)"),
    (np.ones((2, 4)), "expected 4 cable lengths"),
    (np.array([2.0, np.nan, 2.0, 2.0]), "finite: cable\\(s\\) \\[1\\] are \\[nan\\]"),
    (np.array([2.0, 2.0, np.inf, 2.0]), "finite: cable\\(s\\) \\[2\\]"),
    (np.array([2.0, 2.0, 2.0, -0.1]), ">= 0 m: cable\\(s\\) \\[3\\]"),
])
def test_bad_lengths_raise_naming_what(lengths, match):
    fk = ForwardKinematics(A)
    with pytest.raises(ValueError, match=match):
        fk.solve(lengths)
    with pytest.raises(ValueError, match=match):
        fk.cold_start(lengths)


@pytest.mark.parametrize("anchors, match", [
    (A[:2], "at least 3 cables"),
    (A[:, :2], "\\(m, 3\\)"),
    (np.array([[0.0, 0, 3], [1, 0, 3], [2, 0, 3]]), "one line"),
    (np.array([[0.0, 0, 3], [1, 0, np.nan], [2, 1, 3]]), "finite"),
])
def test_bad_anchors_raise(anchors, match):
    with pytest.raises(ValueError, match=match):
        ForwardKinematics(anchors)


def test_bad_guess_raises():
    with pytest.raises(ValueError, match="guess must be a finite 3-D point"):
        ForwardKinematics(A).solve(cable_lengths(A, np.array([0.0, 0, 1])), np.array([0.0, 1]))
