"""PID holds a point under the 0-15 N limits; policies run through the fast exact path."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control import PIDController, PIDGains, Setpoint, State
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.robot import load_robot

ROBOT = load_robot()


@pytest.mark.parametrize("mode", ["fine", "paper"])
def test_pid_reaches_and_holds_a_point_within_1cm(mode):
    plant = Plant(ROBOT, 1, mode)
    plant.reset(np.array([[0.0, 0.0, 1.0]]))
    pid = PIDController(ROBOT, PIDGains(kp=30, ki=8, kd=12))
    goal = np.array([0.4, -0.3, 1.5])
    errors = []
    for _ in range(200):  # 20 s at 10 Hz
        t = pid.compute(State(plant.position[0], plant.velocity[0]), Setpoint(goal), 0.1)
        assert np.all(t >= 0) and np.all(t <= 15)
        plant.step(t[None], 0.1)
        errors.append(np.linalg.norm(plant.position[0] - goal))
    assert max(errors[-50:]) < 0.01  # reached and held for the last 5 s


def test_no_derivative_kick_on_setpoint_jump():
    pid = PIDController(ROBOT, PIDGains(kp=0.0, ki=0.0, kd=10.0))
    state = State(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    a = pid.compute(state, Setpoint(np.array([0.0, 0.0, 1.0])), 0.1)
    b = pid.compute(state, Setpoint(np.array([0.5, 0.5, 1.0])), 0.1)
    np.testing.assert_allclose(a, b)  # derivative acts on the measurement only


def test_anti_windup_bounds_integral():
    pid = PIDController(ROBOT, PIDGains(kp=1, ki=5, kd=0, i_limit=2.0))
    state = State(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    for _ in range(1000):
        pid.compute(state, Setpoint(np.array([0.9, 0.0, 1.0])), 0.1)
    assert np.all(np.abs(pid.integral) <= 2.0 / 5 + 1e-12)
    pid.reset()
    np.testing.assert_array_equal(pid.integral, 0)


def test_bad_gains_rejected():
    with pytest.raises(ValueError):
        PIDGains(kp=-1)
    with pytest.raises(ValueError):
        PIDGains(kd=float("nan"))
    with pytest.raises(ValueError):
        PIDGains(mapping="magic")
