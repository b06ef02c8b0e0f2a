""":class:`~cdpr_ros.control.model_based.ModelBasedController` for N robots in one numpy call.

The training env of a residual policy (:mod:`cdpr_ros.rl.residual_task`) runs the model-based
controller under every robot at every step; a Python loop over robots would cost more than the
physics. This is the same controller, batched: the same feedback (approach velocity, bounded
norm, integral frozen while limited), the same jerk feed-forward and look-ahead, the same
four-cable closed-form distribution (:func:`~cdpr_ros.model.tension_qp.tension_line`), and, for
the rare rows whose wrench no tensions within the limits produce, the same
:func:`~cdpr_ros.model.tension_qp.distribute` call, row by row. It is tested equal to the
one-robot controller; there is no tension-rate limit (the evaluated controller has none).
"""

from __future__ import annotations

import numpy as np

from cdpr_ros.control.model_based import ModelBasedGains, lookahead
from cdpr_ros.model.kinematics import jacobian
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.model.tension_qp import distribute, feasible_interval, tension_line


def approach_velocities(error: np.ndarray, gains: ModelBasedGains, dt: float) -> np.ndarray:
    """:func:`~cdpr_ros.control.model_based.approach_velocity` of each row of ``error``
    (N, 3)."""
    rate = gains.kp / gains.kd
    a_max = gains.max_accel
    size = np.linalg.norm(error, axis=1)
    linear = a_max / rate**2 if rate > 0 else np.inf
    out = rate * error
    far = size > linear
    if np.any(far):
        lag = a_max * dt
        at_linear = a_max / rate
        x0 = linear - ((at_linear + lag) ** 2 - lag**2) / (2.0 * a_max)
        speed = np.sqrt(2.0 * a_max * (size[far] - x0) + lag**2) - lag
        out[far] = error[far] * (speed / size[far])[:, None]
    return out


class BatchedModelBased:
    """N independent model-based controllers with shared gains and control period ``dt``."""

    def __init__(self, robot: RobotDescription, gains: ModelBasedGains, n: int,
                 dt: float) -> None:
        if robot.n_cables != 4:
            raise ValueError(f"the batched controller has the four-cable closed form only, "
                             f"the robot has {robot.n_cables} cables")
        if not gains.kd > 0:
            raise ValueError("the batched controller needs kd > 0")
        self.robot = robot
        self.gains = gains
        self.n = n
        self.dt = float(dt)
        self.integral = np.zeros((n, 3))
        self.limited = np.zeros(n, dtype=bool)
        self.last_accel = np.zeros((n, 3))
        self.has_last = np.zeros(n, dtype=bool)
        self.commanded_accel = np.zeros((n, 3))
        self.projections = 0

    def reset(self, mask: np.ndarray | None = None) -> None:
        idx = slice(None) if mask is None else mask
        self.integral[idx] = 0.0
        self.limited[idx] = False
        self.last_accel[idx] = 0.0
        self.has_last[idx] = False

    def desired_acceleration(self, position: np.ndarray, velocity: np.ndarray,
                             ref_position: np.ndarray, ref_velocity: np.ndarray,
                             ref_acceleration: np.ndarray) -> np.ndarray:
        g, dt = self.gains, self.dt
        error = ref_position - position
        d_error = ref_velocity - velocity
        if g.ki > 0:
            bound = g.i_limit / g.ki
            grow = ~self.limited[:, None]
            self.integral = np.where(grow, np.clip(self.integral + error * dt, -bound, bound),
                                     self.integral)
        jerk = np.zeros_like(error)
        if g.jerk_ff:
            jerk = np.where(self.has_last[:, None], (ref_acceleration - self.last_accel) / dt,
                            0.0)
        self.last_accel = np.array(ref_acceleration, dtype=np.float64)
        self.has_last[:] = True
        feedback = g.kd * (approach_velocities(error, g, dt) + d_error)
        feedback = feedback + g.ki * self.integral
        size = np.linalg.norm(feedback, axis=1)
        self.limited = size > g.max_accel
        scale = np.where(self.limited, g.max_accel / np.maximum(size, 1e-300), 1.0)
        return ref_acceleration + lookahead(g, dt) * jerk + feedback * scale[:, None]

    def compute(self, position: np.ndarray, velocity: np.ndarray, ref_position: np.ndarray,
                ref_velocity: np.ndarray, ref_acceleration: np.ndarray,
                extra_accel: np.ndarray | None = None) -> np.ndarray:
        """Tensions (N, 4) for every robot's state and setpoint (each (N, 3)); ``extra_accel``
        (N, 3) is added to the loop's acceleration, as in the one-robot controller."""
        robot, dt = self.robot, self.dt
        accel = self.desired_acceleration(position, velocity, ref_position, ref_velocity,
                                          ref_acceleration)
        if extra_accel is not None:
            accel = accel + extra_accel
        self.commanded_accel = accel
        s = lookahead(self.gains, dt)
        ahead = position + s * velocity + 0.5 * s * s * accel
        wrench = robot.mass * (accel - robot.gravity_vector)
        jac = jacobian(robot.anchors, ahead)
        lo, hi = robot.tension_min, robot.tension_max
        mid = np.full(4, 0.5 * (lo + hi))
        t_p, k = tension_line(jac, wrench)
        s_lo, s_hi = feasible_interval(t_p, k, lo, hi)
        along = np.clip(np.einsum("ni,ni->n", mid - t_p, k), s_lo, s_hi)
        tensions = np.clip(t_p + along[:, None] * k, lo, hi)
        for i in np.flatnonzero(~(s_lo <= s_hi)):
            result = distribute(jac[i], wrench[i], lo, hi, prefer=mid)
            tensions[i] = result.tensions
            self.projections += 1
            self.limited[i] = True
        return tensions
