"""The per-command fast paths (#16) give today's outputs: the closed-form four-cable tension
line against the pseudo-inverse and SVD it replaced, the plain-float distribution and PID
against the numpy ones, over thousands of random states across the workspace, saturating ones
included, and the fallbacks where the closed form does not apply."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.model_based import ModelBasedController
from cdpr_ros.control.pid import PIDController, PIDGains
from cdpr_ros.model.kinematics import distribute_point4, distribute_tensions, jacobian
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.tension_qp import (
    distribute,
    feasible_interval,
    interval_point,
    tension_line,
    tension_line_point,
)

ROBOT = load_robot()
TOL = 1e-9  # N: equal to round-off (measured: < 1e-12)


def positions(rng: np.random.Generator, k: int) -> np.ndarray:
    box = ROBOT.workspace
    return rng.uniform(box.low, box.high, (k, 3))


def line_before(jac: np.ndarray, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tension_line as it was: pseudo-inverse and SVD."""
    jt = -np.swapaxes(jac, -1, -2)
    t_p = np.einsum("...ij,...j->...i", np.linalg.pinv(jt), wrench)
    return t_p, np.linalg.svd(jt)[2][..., -1, :]


def exact_before(jac: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 prefer: np.ndarray) -> np.ndarray | None:
    """tension_qp._exact for four cables as it was (numpy, pinv + SVD)."""
    t_p, k = line_before(jac, w)
    s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
    if not s_lo <= s_hi:
        return None
    s = np.clip(np.einsum("i,i->", prefer - t_p, k), s_lo, s_hi)
    return np.clip(t_p + s * k, lo, hi)


def test_closed_form_line_is_the_pinv_and_svd_one():
    rng = np.random.default_rng(1)
    p = positions(rng, 4000)
    w = rng.normal(0.0, 20.0, (4000, 3))
    jac = jacobian(ROBOT.anchors, p)
    t_old, k_old = line_before(jac, w)
    t_batch, k_batch = tension_line(jac, w)  # the batched one is unchanged, bit for bit
    np.testing.assert_array_equal(t_batch, t_old)
    np.testing.assert_array_equal(k_batch, k_old)
    for i in range(0, 4000, 7):
        t_p, k = tension_line_point(jac[i].tolist(), w[i].tolist())
        np.testing.assert_allclose(t_p, t_old[i], atol=TOL, rtol=0)
        np.testing.assert_allclose(np.array(k) * np.sign(np.dot(k, k_old[i])), k_old[i],
                                   atol=1e-12, rtol=0)
        lo, hi = [0.0, 1.0, 0.0, 2.0], [15.0, 15.0, 14.0, 15.0]
        np.testing.assert_allclose(interval_point(t_p, k, lo, hi), feasible_interval(
            np.array(t_p), np.array(k), np.array(lo), np.array(hi)), atol=1e-9, rtol=1e-12)


def test_coplanar_cables_fall_back_to_the_svd():
    flat = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    assert tension_line_point(flat, [1.0, 0.0, 0.0]) is None
    t_p, k = tension_line(np.array(flat), np.array([1.0, 0.0, 0.0]))  # the SVD: no error
    assert np.all(np.isfinite(t_p)) and np.isclose(np.linalg.norm(k), 1.0)
    # the exit points of a robot all at the end effector's height: J^T J is singular there
    assert distribute_point4([[0, 0, 1.0], [1, 0, 1.0], [0, 1, 1.0], [1, 1, 1.0]],
                             [0.5, 0.5, 1.0], [0.0, 0.0, 1.0], 0.0, 15.0, True) is None


def test_point_distribution_is_the_batched_one():
    rng = np.random.default_rng(2)
    p = positions(rng, 3000)
    force = rng.normal(0.0, 15.0, (3000, 3)) + [0.0, 0.0, 9.81]
    for clip in (True, False):
        batched = distribute_tensions(ROBOT, p, force, clip=clip)  # numpy, all at once
        single = np.array([distribute_tensions(ROBOT, p[i], force[i], clip=clip)
                           for i in range(len(p))])
        assert np.max(np.abs(single - batched)) < TOL, clip


def test_distribute_for_one_wrench_is_what_it_was():
    """tension_qp.distribute (the model-based controller's): the fast exact path, the rate
    window's per-cable bounds and the projected (infeasible) case."""
    rng = np.random.default_rng(3)
    p = positions(rng, 2000)
    w = rng.normal(0.0, 4.0, (2000, 3)) + [0.0, 0.0, 9.81]
    jac = jacobian(ROBOT.anchors, p)
    mid = np.full(4, 7.5)
    infeasible = 0
    for i in range(len(p)):
        lo = rng.uniform(0.0, 1.0, 4) if i % 2 else np.zeros(4)
        hi = lo + rng.uniform(6.0, 15.0, 4)
        before = exact_before(jac[i], w[i], lo, hi, mid)
        result = distribute(jac[i], w[i], lo, hi, prefer=mid)
        if before is None:
            infeasible += 1
            assert not result.feasible
        else:
            assert result.feasible
            assert np.max(np.abs(result.tensions - before)) < TOL
    assert 100 < infeasible < 1900, infeasible  # both kinds were met


@pytest.mark.parametrize("period", [0.01, 0.1])
def test_pid_fast_path_gives_the_numpy_path_s_commands(period):
    """Two PIDs, one on each path, along the same random sequence (the integral and the
    saturation flag carried over): the same tensions at every step."""
    rng = np.random.default_rng(4)
    gains = load_gains(None, period)
    fast, slow = PIDController(ROBOT, gains), PIDController(ROBOT, gains)
    p = positions(rng, 1)[0]
    saturated = 0
    for _ in range(3000):
        p = np.clip(p + rng.normal(0.0, 0.02, 3), ROBOT.workspace.low, ROBOT.workspace.high)
        state = State(p, rng.normal(0.0, 0.3, 3))
        setpoint = Setpoint(p + rng.normal(0.0, 0.05 if rng.random() < 0.9 else 0.5, 3),
                            rng.normal(0.0, 0.3, 3), rng.normal(0.0, 1.0, 3))
        a = fast.compute(state, setpoint, period)
        b = slow._compute(state, setpoint, period)
        assert np.max(np.abs(a - b)) < TOL
        np.testing.assert_allclose(fast.integral, slow.integral, atol=1e-12, rtol=0)
        assert fast.saturated == slow.saturated
        saturated += fast.saturated
    assert 30 < saturated < 2970  # the anti-windup branch was exercised both ways


def test_pid_fast_path_takes_lists_and_leaves_other_mappings_alone():
    gains = PIDGains()
    pid = PIDController(ROBOT, gains)
    state = State([0.5, 0.0, 1.0], [0.0, 0.0, 0.0])  # lists, not arrays
    setpoint = Setpoint(np.array([0.52, 0.0, 1.0]))
    np.testing.assert_allclose(pid.compute(state, setpoint, 0.1),
                               PIDController(ROBOT, gains)._compute(state, setpoint, 0.1),
                               atol=TOL, rtol=0)
    transpose = PIDController(ROBOT, PIDGains(mapping="transpose"))
    assert transpose.compute(state, setpoint, 0.1).shape == (4,)


def test_model_based_controller_commands_are_unchanged_by_the_fast_path(monkeypatch):
    """The model-based controller along a random sequence, with the fast exact path and with
    tension_qp's _exact as it was."""
    import cdpr_ros.model.tension_qp as tq
    from cdpr_ros.control.gains import load_table
    from cdpr_ros.control.model_based import ModelBasedGains

    rng = np.random.default_rng(5)
    gains = load_table(ModelBasedGains, None, 0.1)
    states = []
    p = positions(rng, 1)[0]
    for _ in range(1500):
        p = np.clip(p + rng.normal(0.0, 0.02, 3), ROBOT.workspace.low, ROBOT.workspace.high)
        states.append((State(p, rng.normal(0.0, 0.3, 3)),
                       Setpoint(p + rng.normal(0.0, 0.05, 3), rng.normal(0.0, 0.3, 3),
                                rng.normal(0.0, 1.0, 3))))

    def run() -> np.ndarray:
        controller = ModelBasedController(ROBOT, gains, max_tension_rate=40.0)
        return np.array([controller.compute(s, sp, 0.1) for s, sp in states])

    fast = run()
    monkeypatch.setattr(tq, "_exact", lambda jac, w, lo, hi, prefer:
                        exact_before(jac, w, lo, hi, prefer) if jac.shape[0] == 4
                        else tq.solve_tensions(-jac.T, w, lo, hi, prefer))
    before = run()
    assert np.max(np.abs(fast - before)) < TOL


def shipped_policies() -> list[str]:
    import json

    from cdpr_ros.paths import policies_dir

    return sorted(json.loads((policies_dir() / "manifest.json").read_text())["policies"])


@pytest.mark.parametrize("name", shipped_policies())
def test_policy_fast_path_is_bit_for_bit_the_numpy_one(name):
    """Every shipped policy: the kept-buffer network and the plain-float observation and
    action mapping give the very bits of build_observation -> network -> actions_to_tensions."""
    from cdpr_ros.policy.factory import policy_from_file
    from cdpr_ros.rl.task import actions_to_tensions

    controller = policy_from_file(ROBOT, name)
    rng = np.random.default_rng(6)
    for _ in range(300):
        p = positions(rng, 1)[0]
        state = State(p, rng.normal(0.0, 1.5, 3))  # beyond max_speed now and then: clipped
        setpoint = Setpoint(p + rng.normal(0.0, 0.1, 3), rng.normal(0.0, 1.5, 3),
                            rng.normal(0.0, 1.0, 3))
        dt = float(rng.choice([0.02, 0.1, 0.3]))
        obs = controller.observation(state, setpoint, dt)
        np.testing.assert_array_equal(controller.fast.single(obs), controller.fast(obs))
        if controller.config.base != "none":
            continue  # the residual controller: its own compute, already on single()
        before = np.clip(actions_to_tensions(ROBOT, controller.config, controller.fast(obs)),
                         ROBOT.tension_min, ROBOT.tension_max)
        np.testing.assert_array_equal(controller.compute(state, setpoint, dt), before)
