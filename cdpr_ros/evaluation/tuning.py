"""PID gain tuning per control period with scipy, on trajectories not used for evaluation."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from cdpr_ros.control.pid import PIDController, PIDGains
from cdpr_ros.evaluation.protocols import run_timed, run_waypoints
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.rl.task import TaskConfig

# Tuning set: an off-centre, smaller, higher circle (waypoints and timed) and a few long
# point-to-point hops. None of these is the circle, spiral 1 or spiral 2 of the evaluation.
TUNING_CENTRE = (0.15, -0.1, 1.6)
TUNING_RADIUS = 0.35
HOPS = np.array([[0.0, 0.0, 1.2], [0.6, 0.4, 1.0], [-0.5, 0.6, 1.8], [-0.4, -0.7, 0.8],
                 [0.3, -0.2, 2.2], [0.0, 0.0, 1.2]])


def tuning_cost(robot: RobotDescription, gains: PIDGains, dt: float, mode: str = "fine",
                budget_s: float = 3.2) -> float:
    """Sum of waypoint-protocol and timed RMS (m) on the tuning set."""
    steps = max(1, int(round(budget_s / dt)))
    config = TaskConfig(dt=dt, mode=mode, max_steps=steps)
    ring = waypoints("circle", 16, TUNING_CENTRE, TUNING_RADIUS)
    cost = 0.0
    for pts in (ring, HOPS):
        cost += run_waypoints(PIDController(robot, gains), robot, pts, config).rms
    timed = make_timed("circle", period=8.0, centre=TUNING_CENTRE, radius=TUNING_RADIUS)
    cost += run_timed(PIDController(robot, gains), robot, timed, dt, mode).rms
    return float(cost)


def tune_pid(robot: RobotDescription, dt: float, mode: str = "fine",
             start: PIDGains | None = None, max_evals: int = 80,
             budget_s: float = 3.2) -> tuple[PIDGains, float]:
    """Nelder-Mead over log(Kp, Ki, Kd); returns the best gains and their tuning cost.

    The default start scales with ``dt`` so that it is stable in discrete time (a double
    integrator under PD needs roughly Kp dt^2 / m and Kd dt / m below 1): Kp = 0.3 m / dt^2,
    Kd = 0.8 m / dt, Ki = Kp / 3, capped at the gains that suit dt = 0.1 s.
    """
    m = robot.mass
    kp0 = min(30.0, 0.3 * m / dt**2)
    base = start or PIDGains(kp=kp0, ki=kp0 / 3.0, kd=min(10.0, 0.8 * m / dt))

    def gains_of(x: np.ndarray) -> PIDGains:
        kp, ki, kd = np.exp(np.clip(x, -6.0, 7.0))
        return PIDGains(kp=float(kp), ki=float(ki), kd=float(kd), gravity_ff=base.gravity_ff,
                        mapping=base.mapping, accel_ff=base.accel_ff, i_limit=base.i_limit)

    def cost(x: np.ndarray) -> float:
        value = tuning_cost(robot, gains_of(x), dt, mode, budget_s)
        return value if np.isfinite(value) else 1e3

    x0 = np.log([base.kp, base.ki, base.kd])
    res = minimize(cost, x0, method="Nelder-Mead",
                   options={"maxfev": max_evals, "xatol": 0.02, "fatol": 1e-5,
                            "initial_simplex": x0 + np.vstack([np.zeros(3), 0.7 * np.eye(3)])})
    return gains_of(res.x), float(res.fun)
