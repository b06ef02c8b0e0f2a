"""Dynamics: paper mode step-exact, fine mode against analytic solutions and RK45."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cdpr_ros.model.dynamics import Plant, Realism, step_fine, step_paper
from cdpr_ros.model.kinematics import static_tensions
from cdpr_ros.model.robot import load_robot

ROBOT = load_robot()
A = ROBOT.anchors


def paper_step_by_hand(p, v, t, dt):
    """REFERENCE.md, written out independently: a = (-J^T t)/m + (0,0,-g)."""
    force = np.zeros(3)
    for i in range(4):
        d = p - A[i]
        force -= t[i] * d / np.linalg.norm(d)
    a = force / 1.0 + np.array([0, 0, -9.81])
    return p + dt * v, np.clip(v + dt * a, -2, 2)


def test_paper_mode_equals_reference_formulas():
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = rng.uniform(ROBOT.workspace.low, ROBOT.workspace.high)
        v = rng.uniform(-2.5, 2.5, 3)
        t = rng.uniform(0, 15, 4)
        dt = rng.choice([0.1, 0.05, 1 / 60])
        got_p, got_v = step_paper(ROBOT, p[None], v[None], t[None], dt)
        want_p, want_v = paper_step_by_hand(p, v, t, dt)
        np.testing.assert_allclose(got_p[0], want_p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got_v[0], want_v, rtol=0, atol=1e-14)


def test_free_fall_matches_half_g_t_squared():
    p0 = np.array([[0.0, 0.0, 2.5]])
    v0 = np.array([[0.1, -0.2, 0.0]])
    p, v = step_fine(ROBOT, p0, v0, np.zeros((1, 4)), 0.5)
    np.testing.assert_allclose(p[0], [0.05, -0.1, 2.5 - 0.5 * 9.81 * 0.25], atol=1e-12)
    np.testing.assert_allclose(v[0], [0.1, -0.2, -9.81 * 0.5], atol=1e-12)


def test_constant_force_case_is_exact():
    """Static tensions at p hold the mass: with zero velocity it must not move at all."""
    p0 = np.array([[0.3, -0.2, 1.2]])
    t = static_tensions(ROBOT, p0)
    p, v = step_fine(ROBOT, p0, np.zeros((1, 3)), t, 1.0)
    np.testing.assert_allclose(p, p0, atol=1e-12)
    np.testing.assert_allclose(v, 0, atol=1e-12)


def test_fine_mode_converges_to_rk45_reference():
    p0 = np.array([0.2, 0.1, 1.0])
    v0 = np.array([0.3, -0.1, 0.2])
    t = np.array([2.0, 6.0, 4.0, 1.0])

    def rhs(_, y):
        d = y[:3] - A
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        return np.concatenate([y[3:], -(u * t[:, None]).sum(0) + [0, 0, -9.81]])

    ref = solve_ivp(rhs, (0, 0.5), np.concatenate([p0, v0]), rtol=1e-12, atol=1e-12).y[:, -1]
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        p, v = step_fine(ROBOT, p0[None], v0[None], t[None], 0.5, physics_dt=h)
        errs.append(np.linalg.norm(p[0] - ref[:3]))
    assert errs[-1] < 1e-6
    assert errs[0] / errs[1] == pytest.approx(4, rel=0.2)  # second order


def test_batched_and_single_agree_exactly():
    rng = np.random.default_rng(3)
    n = 7
    p = rng.uniform(ROBOT.workspace.low, ROBOT.workspace.high, (n, 3))
    v = rng.uniform(-1, 1, (n, 3))
    t = rng.uniform(0, 15, (n, 4))
    for mode in ("paper", "fine"):
        batch = Plant(ROBOT, n, mode)
        batch.reset(p, v)
        batch.step(t, 0.1)
        for i in range(n):
            one = Plant(ROBOT, 1, mode)
            one.reset(p[i:i + 1], v[i:i + 1])
            one.step(t[i:i + 1], 0.1)
            np.testing.assert_array_equal(one.position[0], batch.position[i])
            np.testing.assert_array_equal(one.velocity[0], batch.velocity[i])


def test_eight_cable_robot_simulates():
    robot = load_robot("cdpr8")
    plant = Plant(robot, 2)
    plant.reset(np.array([[0.0, 0.0, 1.0], [0.2, 0.1, 1.5]]))
    hold = static_tensions(robot, plant.position)
    plant.step(hold, 0.5)
    np.testing.assert_allclose(plant.position, [[0.0, 0.0, 1.0], [0.2, 0.1, 1.5]], atol=1e-9)


def test_plant_clips_and_rejects_bad_commands():
    plant = Plant(ROBOT, 1)
    plant.reset(np.array([[0.0, 0.0, 1.0]]))
    plant.step(np.array([[-5.0, 20.0, 7.0, 3.0]]), 0.1)
    np.testing.assert_array_equal(plant.applied, [[0.0, 15.0, 7.0, 3.0]])
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.array([[np.nan, 1, 1, 1]]), 0.1)
    with pytest.raises(ValueError, match="shape"):
        plant.step(np.array([[1.0, 1.0, 1.0]]), 0.1)
    with pytest.raises(ValueError, match="integration mode"):
        Plant(ROBOT, 1, mode="rk9")


def test_realism_delay_and_mass_error():
    p0 = np.array([[0.0, 0.0, 1.0]])
    hold = static_tensions(ROBOT, p0)
    delayed = Plant(ROBOT, 1, realism=Realism(delay_steps=1))
    delayed.reset(p0)
    delayed.step(hold, 0.1)  # first period: nothing arrived yet -> zero tension, free fall
    assert delayed.position[0, 2] == pytest.approx(1.0 - 0.5 * 9.81 * 0.01, abs=1e-9)
    heavy = Plant(ROBOT, 1, realism=Realism(mass_error=0.2))
    heavy.reset(p0)
    heavy.step(hold, 0.1)  # 1.2 kg held by tensions for 1 kg: sinks at about g/6
    # (not exactly: the cable angles change as it sinks 8 mm, hence the 50 um tolerance)
    assert heavy.position[0, 2] == pytest.approx(1.0 - 0.5 * 9.81 * (0.2 / 1.2) * 0.01, abs=5e-5)
    noisy = Plant(ROBOT, 1, realism=Realism(sensor_noise=0.001), seed=0)
    noisy.reset(p0)
    assert not np.array_equal(noisy.observe()[0], p0)
    np.testing.assert_array_equal(noisy.position, p0)
    with pytest.raises(ValueError):
        Realism(delay_steps=-1)
