"""PID in cable space through the Jacobian (the paper's controller, made honest).

Force command ``f = Kp e + Ki int(e) + Kd (v_ref - v) [+ m a_ref]`` with ``e = p_ref - p``.
The derivative acts on the measured velocity (plus the reference velocity as feed-forward),
so a setpoint jump gives no derivative kick. Two mappings to tensions:

* ``transpose`` (the paper): ``t = -J f`` (+ the static gravity tensions when
  ``gravity_ff``);
* ``distribution``: the tensions nearest mid-range that produce ``f - m g`` exactly
  (gravity always compensated), see :func:`~cdpr_ros.model.kinematics.distribute_tensions`.

Output is clipped to the tension limits. Anti-windup: the integral only grows while no cable
is saturated, and each axis of it is bounded by ``i_limit`` (N / Ki).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.model.kinematics import distribute_tensions, jacobian, static_tensions
from cdpr_ros.model.robot import RobotDescription

MAPPINGS = ("distribution", "transpose")  # force-to-tension mappings, see the module docstring


@dataclass
class PIDGains:
    kp: float = 12.0
    ki: float = 6.5
    kd: float = 10.0
    gravity_ff: bool = True
    mapping: str = "distribution"
    accel_ff: bool = True
    i_limit: float = 10.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "i_limit"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"PID gain {name} must be finite and >= 0, got {value}")
        if self.mapping not in MAPPINGS:
            raise ValueError(f"mapping must be 'transpose' or 'distribution', got {self.mapping!r}")


class PIDController:
    """Cable-space PID for a point-mass CDPR with any number of cables."""

    name = "pid"

    def __init__(self, robot: RobotDescription, gains: PIDGains | None = None) -> None:
        self.robot = robot
        self.gains = gains or PIDGains()
        self.integral = np.zeros(3)
        self.saturated = False

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self.saturated = False

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        g, robot = self.gains, self.robot
        p = np.asarray(state.position, dtype=np.float64)
        error = np.asarray(setpoint.position, dtype=np.float64) - p
        if not self.saturated:
            self.integral = self.integral + error * dt
            if g.ki > 0:
                bound = g.i_limit / g.ki
                self.integral = np.clip(self.integral, -bound, bound)
        force = (g.kp * error + g.ki * self.integral
                 + g.kd * (np.asarray(setpoint.velocity) - np.asarray(state.velocity)))
        if g.accel_ff:
            force = force + robot.mass * np.asarray(setpoint.acceleration)
        if g.mapping == "distribution":
            raw = distribute_tensions(robot, p, force - robot.mass * robot.gravity_vector,
                                      clip=False)
        else:
            raw = -jacobian(robot.anchors, p) @ force
            if g.gravity_ff:
                raw = raw + static_tensions(robot, p)
        tensions = np.clip(raw, robot.tension_min, robot.tension_max)
        self.saturated = bool(np.any(np.abs(tensions - raw) > 1e-9))
        return tensions
