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
from cdpr_ros.model.kinematics import (
    distribute_point4,
    distribute_tensions,
    jacobian,
    static_tensions,
)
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
        self._anchors = robot.anchors.tolist()  # the per-command path's plain floats
        self._gravity = robot.gravity_vector.tolist()

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self.saturated = False

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        if self.robot.n_cables == 4 and self.gains.mapping == "distribution":
            fast = self._compute_point4(state, setpoint, dt)
            if fast is not None:
                return fast
        return self._compute(state, setpoint, dt)

    def _compute_point4(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray | None:
        """:meth:`_compute` for four cables with the distribution mapping, in plain floats
        (about 15 us per command against 170; equal to round-off, tests/test_fast_paths.py);
        None where the cables are nearly coplanar (the numpy path then)."""
        g, robot = self.gains, self.robot
        px, py, pz = _floats(state.position)
        vx, vy, vz = _floats(state.velocity)
        rx, ry, rz = _floats(setpoint.position)
        ex, ey, ez = rx - px, ry - py, rz - pz
        ix, iy, iz = self.integral.tolist()
        if not self.saturated:
            ix, iy, iz = ix + ex * dt, iy + ey * dt, iz + ez * dt
            if g.ki > 0:
                b = g.i_limit / g.ki
                ix = -b if ix < -b else b if ix > b else ix
                iy = -b if iy < -b else b if iy > b else iy
                iz = -b if iz < -b else b if iz > b else iz
        wvx, wvy, wvz = _floats(setpoint.velocity)
        m = robot.mass
        ax, ay, az = _floats(setpoint.acceleration) if g.accel_ff else (0.0, 0.0, 0.0)
        gx, gy, gz = self._gravity
        wrench = [g.kp * ex + g.ki * ix + g.kd * (wvx - vx) + m * ax - m * gx,
                  g.kp * ey + g.ki * iy + g.kd * (wvy - vy) + m * ay - m * gy,
                  g.kp * ez + g.ki * iz + g.kd * (wvz - vz) + m * az - m * gz]
        lo, hi = robot.tension_min, robot.tension_max
        raw = distribute_point4(self._anchors, [px, py, pz], wrench, lo, hi, clip=False)
        if raw is None:
            return None
        tensions = [lo if t < lo else hi if t > hi else t for t in raw]
        self.integral = np.array((ix, iy, iz))
        self.saturated = any(abs(t - r) > 1e-9 for t, r in zip(tensions, raw, strict=True))
        return np.array(tensions)

    def _compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        """The controller for any robot and mapping, in numpy."""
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


def _floats(vector: np.ndarray) -> list[float]:
    """A state's or setpoint's 3 components as floats (an array's fast path, a list's too)."""
    return vector.tolist() if isinstance(vector, np.ndarray) else [float(x) for x in vector]
