"""Model-based controller: inverse dynamics of the point mass with feed-forward, ZOH-aware.

The cables must give the mass the acceleration

    a = a_ref(t + s*) + Kp e + Kd de + Ki int(e),     e = p_ref - p, de = v_ref - v,

so the wrench they exert is ``w = m (a - g)``, distributed to tensions nearest mid-range with
``-J^T t = w`` exactly (:func:`~cdpr_ros.model.tension_qp.distribute`: closed form for four
cables, a QP with the equality as a constraint otherwise, an optional tension-rate limit);
a wrench no tensions within the limits produce is projected to the nearest one that some do
(a QP) and counted (:attr:`ModelBasedController.projections`).

Zero-order hold. The tensions are held for the control period ``h``; meanwhile the reference
acceleration changes (its jerk) and so does the cable force, because the cables turn as the
mass moves. Both make the acceleration error drift linearly over the period, at ``a'``. A
command that is right at time ``s`` into the period leaves, per period, a position residual
``h^2/2 a' (h/3 - s)`` and a velocity residual ``h a' (h/2 - s)``. Through the sampled loop
(``e_{k+1} = A e_k + residual`` with the ZOH double integrator under this PD, the integral
left out) the steady-state position error is ``(I - A)^-1 residual``, whose position part is
proportional to ``(h/2 - s) - Kd h^2 / 12``. It vanishes at

    s* = h/2 - Kd h^2 / 12            (clipped to [0, h/2]),

so both are taken at ``s*``: the reference acceleration ``a_ref + s* j`` (the jerk ``j`` from
the last two setpoints' accelerations, ``jerk_ff``) and the Jacobian at the predicted position
``p + v s* + a s*^2 / 2``. (``s* = h/2``, the mid-period reference, cancels the velocity
residual only: with the deadbeat gains on the 10 Hz circle it leaves 5x the error of ``s*``.)

Large errors (a waypoint 0.5 m away): the feedback is written ``Kd (v_app(e) + de)``, where the
approach velocity ``v_app`` is ``(Kp/Kd) e`` near the reference (the PD above) and, further
out, the speed from which ``max_accel`` stops the mass in the remaining distance
(:func:`approach_velocity`); the feedback's norm is bounded by ``max_accel``. A PD merely
saturated there overshoots by metres. The integral grows only while the feedback was not
bounded and the wrench was produced exactly; its acceleration is bounded by ``i_limit``.

Gains: ``Kp`` (1/s^2), ``Kd`` (1/s), ``Ki`` (1/s^3) act on accelerations, so the loop does not
depend on the mass. :meth:`ModelBasedGains.deadbeat` gives the gains that bring the sampled
error of the ZOH double integrator to zero in two periods (``Kp = 1/h^2``, ``Kd = 3/(2h)``),
:meth:`ModelBasedGains.double_pole` those that put both poles at ``p`` (no ringing). The tuner
moves ``p`` and ``Ki`` only: free ``Kp``, ``Kd`` went to gains the waypoint protocol likes
(``Kp h^2`` 1.5) that diverge once the command comes 10 ms (a tenth of the period) after the
state, as it does in the real-time graph; double poles at ``p >= 0`` stand 20 ms. The tuned
table is ``config/model_based_gains.yaml`` (``cdpr-eval tune --controller model_based``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.model.kinematics import jacobian
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.model.tension_qp import Distribution, distribute


@dataclass
class ModelBasedGains:
    """Loop gains on accelerations: kp (1/s^2), kd (1/s), ki (1/s^3), i_limit (m/s^2),
    whether the reference jerk (from successive setpoints) is fed forward, and the bound on
    the feedback acceleration max_accel (m/s^2)."""

    kp: float = 100.0
    kd: float = 15.0
    ki: float = 0.0
    i_limit: float = 2.5
    jerk_ff: bool = True
    max_accel: float = 3.0

    def __post_init__(self) -> None:
        if isinstance(self.max_accel, bool) or not (
                isinstance(self.max_accel, (int, float)) and self.max_accel > 0):
            raise ValueError(f"max_accel must be > 0 m/s^2, got {self.max_accel!r}")
        for name in ("kp", "kd", "ki", "i_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    np.isfinite(value) and value >= 0):
                raise ValueError(f"model-based gain {name} must be finite and >= 0, "
                                 f"got {value!r}")
        if not isinstance(self.jerk_ff, bool):
            raise ValueError(f"jerk_ff must be true or false, got {self.jerk_ff!r}")

    @classmethod
    def double_pole(cls, pole: float, dt: float, ki: float = 0.0) -> ModelBasedGains:
        """The PD that puts both poles of the sampled ZOH double integrator at ``pole`` in
        [0, 1): ``Kp = (1 - p)^2 / dt^2``, ``Kd = (1 - p)(3 + p) / (2 dt)`` (from
        ``z^2 - (2 - Kp dt^2/2 - Kd dt) z + (1 - Kd dt + Kp dt^2/2) = (z - p)^2``); the error
        shrinks by ``p`` a period, without ringing."""
        if not dt > 0:
            raise ValueError(f"control period must be positive, got {dt}")
        if not 0.0 <= pole < 1.0:
            raise ValueError(f"pole must be in [0, 1), got {pole}")
        return cls(kp=(1.0 - pole) ** 2 / dt**2, kd=(1.0 - pole) * (3.0 + pole) / (2.0 * dt),
                   ki=ki)

    @classmethod
    def deadbeat(cls, dt: float) -> ModelBasedGains:
        """Kp = 1/dt^2, Kd = 1.5/dt (both poles at 0): the sampled error of the ZOH double
        integrator is zero after two periods."""
        return cls.double_pole(0.0, dt)


def lookahead(gains: ModelBasedGains, dt: float) -> float:
    """``s* = dt/2 - Kd dt^2 / 12`` in [0, dt/2] (s): where in the held period the feed-forward
    and the Jacobian are taken (module docstring)."""
    return float(min(max(0.5 * dt - gains.kd * dt * dt / 12.0, 0.0), 0.5 * dt))


def approach_velocity(error: np.ndarray, gains: ModelBasedGains, dt: float) -> np.ndarray:
    """Velocity (m/s) towards the reference that the loop asks for on top of ``v_ref``.

    Near it, ``(Kp/Kd) e``, so that the feedback is the PD's ``Kp e + Kd de``. Beyond the
    distance ``d = a_max / (Kp/Kd)^2`` the speed ``v`` from which braking at ``a_max`` stops in
    the remaining distance ``x`` even though the command is held for one more period ``dt``
    first: ``v dt + v^2 / (2 a_max) = x - x0``, i.e. ``sqrt(2 a_max (x - x0) + (a_max dt)^2)
    - a_max dt``, with ``x0`` making it continuous at ``d``. A large error is closed at no more
    than ``a_max`` and without overshoot, where a PD saturated at ``a_max`` overshoots."""
    rate = gains.kp / gains.kd  # 1/s (kd > 0: the caller's business)
    a_max = gains.max_accel
    size = float(np.linalg.norm(error))
    linear = a_max / rate**2 if rate > 0 else np.inf
    if size <= linear:
        return rate * error
    lag = a_max * dt
    at_linear = a_max / rate  # the speed at d, where the two meet
    x0 = linear - ((at_linear + lag) ** 2 - lag**2) / (2.0 * a_max)
    speed = np.sqrt(2.0 * a_max * (size - x0) + lag**2) - lag
    return error * (speed / size)


class ModelBasedController:
    """Inverse-dynamics controller for a point-mass CDPR with any number of cables.

    ``max_tension_rate`` (N/s, 0 = none) bounds each cable's change from the previous command
    (``|t - t_prev| <= rate dt``) in the distribution. Counters: ``steps`` (computes) and
    ``projections`` (wrenches projected because infeasible), kept across :meth:`reset`.
    """

    name = "model_based"

    def __init__(self, robot: RobotDescription, gains: ModelBasedGains | None = None,
                 max_tension_rate: float = 0.0) -> None:
        if isinstance(max_tension_rate, bool) or not (
                np.isfinite(max_tension_rate) and max_tension_rate >= 0):
            raise ValueError(f"max_tension_rate must be finite and >= 0 N/s (0 = none), got "
                             f"{max_tension_rate!r}")
        self.robot = robot
        self.gains = gains or ModelBasedGains()
        self.max_tension_rate = float(max_tension_rate)
        self.steps = 0
        self.projections = 0
        self.last: Distribution | None = None
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self.limited = False  # the last feedback was bounded or its wrench projected
        self.last = None
        self._last_accel: np.ndarray | None = None
        self.commanded_accel = np.zeros(3)

    def desired_acceleration(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        """The acceleration the cables should give over the next period (m/s^2); updates the
        integral and the jerk estimate."""
        g = self.gains
        error = np.asarray(setpoint.position, dtype=np.float64) - np.asarray(state.position)
        d_error = np.asarray(setpoint.velocity, dtype=np.float64) - np.asarray(state.velocity)
        a_ref = np.asarray(setpoint.acceleration, dtype=np.float64)
        if g.ki > 0 and not self.limited:
            bound = g.i_limit / g.ki
            self.integral = np.clip(self.integral + error * dt, -bound, bound)
        jerk = np.zeros(3)
        if g.jerk_ff and self._last_accel is not None:
            jerk = (a_ref - self._last_accel) / dt
        self._last_accel = a_ref.copy()
        if g.kd > 0:
            feedback = g.kd * (approach_velocity(error, g, dt) + d_error)
        else:  # no velocity gain: nothing to shape the approach with
            feedback = g.kp * error
        feedback = feedback + g.ki * self.integral
        size = float(np.linalg.norm(feedback))
        self.limited = size > g.max_accel
        if self.limited:
            feedback = feedback * (g.max_accel / size)
        return a_ref + lookahead(g, dt) * jerk + feedback

    def compute(self, state: State, setpoint: Setpoint, dt: float,
                extra_accel: np.ndarray | None = None) -> np.ndarray:
        """Tensions for the period; ``extra_accel`` (m/s^2, 3) is added to the loop's
        acceleration before the wrench is distributed (a residual policy's correction).
        :attr:`commanded_accel` keeps the acceleration the tensions were computed for."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"control period must be positive, got {dt}")
        robot = self.robot
        accel = self.desired_acceleration(state, setpoint, dt)
        if extra_accel is not None:
            accel = accel + np.asarray(extra_accel, dtype=np.float64)
        self.commanded_accel = accel
        s = lookahead(self.gains, dt)
        ahead = (np.asarray(state.position, dtype=np.float64)
                 + s * np.asarray(state.velocity) + 0.5 * s * s * accel)
        wrench = robot.mass * (accel - robot.gravity_vector)
        lo = np.full(robot.n_cables, robot.tension_min)
        hi = np.full(robot.n_cables, robot.tension_max)
        if self.max_tension_rate > 0 and self.last is not None:
            step = self.max_tension_rate * dt
            lo = np.maximum(lo, self.last.tensions - step)
            hi = np.minimum(hi, self.last.tensions + step)
        mid = 0.5 * (robot.tension_min + robot.tension_max)  # not the rate window's middle
        result = distribute(jacobian(robot.anchors, ahead), wrench, lo, hi, prefer=mid)
        self.steps += 1
        self.projections += int(not result.feasible)
        self.limited = self.limited or not result.feasible
        self.last = result
        return result.tensions.copy()
