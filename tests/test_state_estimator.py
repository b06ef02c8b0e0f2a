"""The state estimator (cdpr_ros.estimation.state_estimator): forward-kinematics positions and
a constant-velocity Kalman filter for the velocity. Its lag / noise trade-off on the circle,
irregular stamps, the first sample, a reset after a stale gap, and rejected samples."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from cdpr_ros.estimation.state_estimator import (
    EstimatorConfig,
    SampleError,
    StateEstimator,
)
from cdpr_ros.model.kinematics import cable_lengths, jacobian
from cdpr_ros.model.robot import load_robot

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fk_accuracy", REPO / "bench" / "fk_accuracy.py")
assert _spec is not None and _spec.loader is not None
fk_accuracy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fk_accuracy)

ROBOT = load_robot("cdpr4")
A = ROBOT.anchors
MS = 1_000_000  # ns


def rates_of(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    return jacobian(A, p) @ v


def test_circle_with_12_bit_encoders_beats_finite_differences():
    """Default filter, 100 Hz, 12-bit encoders on the circle (0.31 m/s): velocity RMS under
    5 mm/s and below finite differences of the same positions; position = forward kinematics,
    so it is the encoders' ~40 um and not the filter's."""
    est = fk_accuracy.circle_velocity_rms(ROBOT, EstimatorConfig(), 100.0)
    fd = fk_accuracy.circle_velocity_rms(ROBOT, None, 100.0)
    assert est["velocity_rms_m_s"] < 5e-3
    assert est["velocity_rms_m_s"] < 0.8 * fd["velocity_rms_m_s"], (est, fd)
    assert est["position_rms_m"] == pytest.approx(fd["position_rms_m"], rel=1e-9)
    assert est["position_rms_m"] < 60e-6


def test_acceleration_noise_trades_lag_for_noise():
    """Larger acceleration_noise: less lag under constant acceleration, more velocity noise at
    rest under white length noise."""
    rng = np.random.default_rng(0)
    p = np.array([0.2, 0.1, 1.0])
    noisy = cable_lengths(A, p) + rng.normal(0.0, 1e-4, (400, 4))
    lags, noise = [], []
    for q in (0.01, 0.1, 1.0):
        cfg = EstimatorConfig(acceleration_noise=q, length_noise=1e-4)
        lags.append(fk_accuracy.lag_s(ROBOT, cfg, 100.0))
        est = StateEstimator(A, cfg)
        v = np.array([est.update(k * 10 * MS, x).velocity for k, x in enumerate(noisy)])
        noise.append(float(np.sqrt(np.mean(np.sum(v[100:] ** 2, axis=1)))))
    assert lags[0] > lags[1] > lags[2] > 0, lags
    assert noise[0] < noise[1] < noise[2], noise
    assert fk_accuracy.lag_s(ROBOT, EstimatorConfig(), 100.0) < 0.01  # default: < 1 period


def test_length_rates_are_fused():
    """With the drives' length rates (quantised as a Dynamixel X reports them) the velocity
    error on the circle drops several-fold; use_rates false ignores them."""
    cfg = EstimatorConfig()
    fused = fk_accuracy.circle_velocity_rms(ROBOT, cfg, 100.0, rates=True)
    alone = fk_accuracy.circle_velocity_rms(ROBOT, cfg, 100.0)
    assert fused["velocity_rms_m_s"] < 1.5e-3
    assert fused["velocity_rms_m_s"] < 0.5 * alone["velocity_rms_m_s"]
    off = fk_accuracy.circle_velocity_rms(ROBOT, dataclasses.replace(cfg, use_rates=False),
                                          100.0, rates=True)
    assert off == alone


def test_irregular_stamps_are_used():
    """Constant velocity sampled at random intervals of 2-18 ms: the filter's velocity
    converges to the true one (a fixed-dt filter would be off by the dt error)."""
    rng = np.random.default_rng(5)
    v = np.array([0.3, -0.2, 0.1])
    p0 = np.array([-0.3, 0.2, 0.9])
    est = StateEstimator(A)
    stamp = 0
    for _ in range(300):
        stamp += int(rng.integers(2, 19)) * MS
        out = est.update(stamp, cable_lengths(A, p0 + v * stamp * 1e-9))
    assert not out.reset and est.resets == 0
    np.testing.assert_allclose(out.velocity, v, atol=1e-6)
    np.testing.assert_allclose(out.position, p0 + v * stamp * 1e-9, atol=1e-9)


def test_irregular_stamps_on_the_circle():
    jittered = fk_accuracy.circle_velocity_rms(ROBOT, EstimatorConfig(), 100.0, jitter=0.4)
    assert jittered["velocity_rms_m_s"] < 6e-3


def test_first_sample_starts_the_filter():
    p, v = np.array([0.1, 0.2, 1.1]), np.array([0.2, 0.0, -0.1])
    est = StateEstimator(A)
    first = est.update(5 * MS, cable_lengths(A, p))
    assert first.reset and first.stamp_ns == 5 * MS
    np.testing.assert_allclose(first.position, p, atol=1e-9)
    np.testing.assert_array_equal(first.velocity, np.zeros(3))  # unknown without rates
    with_rates = StateEstimator(A).update(5 * MS, cable_lengths(A, p), rates_of(p, v))
    np.testing.assert_allclose(with_rates.velocity, v, atol=1e-12)
    assert est.resets == 0  # the first start is not a reset


def test_stale_gap_resets_the_filter():
    """A gap longer than stale_after restarts: cold forward kinematics (the robot may be
    anywhere now), velocity from scratch; a gap just under it does not."""
    cfg = EstimatorConfig(stale_after=0.1)
    v = np.array([0.4, 0.0, 0.0])
    est = StateEstimator(A, cfg)
    for k in range(50):
        est.update(k * 10 * MS, cable_lengths(A, np.array([-0.5, 0, 1]) + v * k * 0.01))
    assert np.linalg.norm(est.update(50 * 10 * MS, cable_lengths(
        A, np.array([-0.5, 0, 1]) + v * 0.5)).velocity - v) < 0.01
    near = est.update(50 * 10 * MS + 99 * MS, cable_lengths(A, np.array([-0.5, 0, 1]) + v * 0.599))
    assert not near.reset
    far = np.array([0.6, -0.8, 2.0])  # 1.5 m away after the gap
    after = est.update(50 * 10 * MS + 99 * MS + 500 * MS, cable_lengths(A, far))
    assert after.reset and est.resets == 1
    np.testing.assert_allclose(after.position, far, atol=1e-9)
    np.testing.assert_array_equal(after.velocity, np.zeros(3))


def test_clock_jumping_back_restarts_but_a_late_sample_is_rejected():
    est = StateEstimator(A, EstimatorConfig(stale_after=0.1))
    lengths = cable_lengths(A, np.array([0.0, 0.0, 1.0]))
    est.update(10_000 * MS, lengths)
    est.update(10_010 * MS, lengths)
    with pytest.raises(SampleError, match="not after the previous") as info:
        est.update(10_010 * MS, lengths)  # the same stamp again
    assert info.value.reason == "stamp_order"
    with pytest.raises(SampleError) as info:
        est.update(9_950 * MS, lengths)  # 60 ms late
    assert info.value.reason == "stamp_order"
    restarted = est.update(1 * MS, lengths)  # a restarted clock
    assert restarted.reset and est.resets == 1


@pytest.mark.parametrize("lengths, rates, reason, match", [
    ([2.0, 2.0, 2.0], None, "wrong_length", "expected 4 cable lengths, got 3"),
    ([2.0, np.nan, 2.0, 2.0], None, "invalid_length", "finite: cable\\(s\\) \\[1\\]"),
    ([2.0, 2.0, -1.0, 2.0], None, "invalid_length", ">= 0 m"),
    (None, [0.0, 0.0], "wrong_length", "expected 4 length rates, got 2"),
    (None, [0.0, np.inf, 0.0, 0.0], "invalid_rate", "length rates must be finite"),
])
def test_bad_samples_are_rejected_and_change_nothing(lengths, rates, reason, match):
    """A rejected sample leaves the filter exactly as it was: the next good sample gives what
    it gives without the bad one."""
    p = np.array([0.0, 0.1, 1.0])
    good = cable_lengths(A, p)
    est, twin = StateEstimator(A), StateEstimator(A)
    for e in (est, twin):
        e.update(0, good)
        e.update(10 * MS, cable_lengths(A, p + 0.001))
    with pytest.raises(SampleError, match=match) as info:
        est.update(20 * MS, good if lengths is None else np.array(lengths),
                   None if rates is None else np.array(rates))
    assert info.value.reason == reason
    a = est.update(30 * MS, cable_lengths(A, p + 0.003))
    b = twin.update(30 * MS, cable_lengths(A, p + 0.003))
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.velocity, b.velocity)


def test_no_solution_is_rejected():
    est = StateEstimator(A, EstimatorConfig(fk_max_iterations=1))
    with pytest.raises(SampleError, match="did not converge") as info:
        est.update(0, cable_lengths(A, np.array([0.0, 0.0, 1.0])) + [0.1, 0.0, 0.0, 0.0])
    assert info.value.reason == "no_solution"


@pytest.mark.parametrize("field, value", [("length_noise", 0.0), ("rate_noise", -1.0),
                                          ("acceleration_noise", float("nan")),
                                          ("stale_after", float("inf"))])
def test_config_checks_its_fields(field, value):
    with pytest.raises(ValueError, match=f"estimator {field} must be a finite number > 0"):
        EstimatorConfig(**{field: value})
