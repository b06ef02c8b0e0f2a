"""Tilt guard: the box end effector must not tilt past a limit; the drums brake before it does.

The tilt is the angle between the end effector's z axis and the vertical
(:attr:`~cdpr_ros.model.mujoco_plant.MujocoPlant.tilt`). The guard is checked every
``interval`` seconds of simulated time and trips when the tilt *predicted* one horizon ahead
reaches the limit::

    tilt + speed * max(horizon, interval) >= limit

``speed`` is :func:`tilt_speed`, the speed of the body's z axis on the unit sphere
(``|omega x z|``), which bounds how fast the tilt can change, whichever way the box swings.
Why this predictor: if the box's angular acceleration is at most ``a``
(:func:`angular_acceleration_bound`), the speed grows by at most ``a s`` in ``s`` seconds (the
centripetal part of the axis's acceleration is normal to its velocity), so a check that did
not trip leaves the tilt below ``limit + a interval^2 / 2`` until the next check, and a trip
holds it there: the tilt never exceeds the limit by more than :func:`overshoot_bound`. A longer
``horizon`` (a real brake's engagement time) trips earlier; the guarantee needs only
``interval``. The price: a box swinging fast back towards upright near the limit trips too.

Like the workspace guard it latches: once tripped it stays tripped, with a one-line
:attr:`TiltGuard.reason`, until :meth:`TiltGuard.clear`. ``limit`` 0 is off. A non-finite
tilt or speed (a diverged simulation) trips it.
"""

from __future__ import annotations

import math

import numpy as np

from cdpr_ros.model.robot import RobotDescription


def tilt_speed(orientation: np.ndarray, angular_velocity: np.ndarray) -> float:
    """How fast the tilt can change now (rad/s): ``|omega x z|``, the speed of the body's z
    axis (``orientation`` w x y z, body to world) under ``angular_velocity`` (world frame)."""
    w, x, y, z = np.asarray(orientation, dtype=np.float64) / np.linalg.norm(orientation)
    axis = np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])
    return float(np.linalg.norm(np.cross(np.asarray(angular_velocity, dtype=np.float64), axis)))


def angular_acceleration_bound(robot: RobotDescription, tension: float | None = None,
                               spin: float = 0.0) -> float:
    """The largest angular acceleration (rad/s^2) the cables can give the end effector: every
    cable pulling ``tension`` (default ``tension_max``; with elastic cables the real tension at
    the end effector may exceed the command) at its attachment's distance from the centre of
    mass, over the least principal moment of inertia; gravity has no moment about the centre.
    ``spin`` (rad/s) adds the gyroscopic term ``(I_max - I_min) spin^2 / 2``, which vanishes for
    equal principal moments (a cube). 0 for a point end effector."""
    body = robot.mechanics.end_effector
    arms = np.linalg.norm(body.attachment_points(robot.n_cables), axis=1)
    inertia = body.principal_inertia(robot.mass)
    pull = robot.tension_max if tension is None else tension
    torque = float(np.sum(arms)) * pull + 0.5 * float(np.ptp(inertia)) * spin * spin
    return torque / float(np.min(inertia))


def overshoot_bound(acceleration: float, interval: float) -> float:
    """How far (rad) past the limit the tilt can get with checks ``interval`` s apart under an
    angular acceleration of at most ``acceleration`` rad/s^2: ``acceleration interval^2 / 2``."""
    return 0.5 * acceleration * interval * interval


class TiltGuard:
    """Check the end effector's tilt against ``limit`` (rad, 0 = off), predicted ``horizon``
    seconds ahead (at least one check interval)."""

    def __init__(self, limit: float = 0.0, horizon: float = 0.0) -> None:
        self.validate(limit, horizon)
        self.limit = limit
        self.horizon = horizon
        self.tripped = False
        self.reason = ""
        self.trips = 0
        self.tilt_at_trip: float | None = None  # rad, where the brakes held it

    @staticmethod
    def validate(limit: float, horizon: float = 0.0) -> None:
        if not (math.isfinite(limit) and 0.0 <= limit <= math.pi):
            raise ValueError(f"tilt limit must be an angle in [0, pi] rad (0 = off), got {limit}")
        if not (math.isfinite(horizon) and horizon >= 0.0):
            raise ValueError(f"tilt horizon must be a finite number >= 0 s, got {horizon}")

    @property
    def enabled(self) -> bool:
        return self.limit > 0.0

    def check(self, tilt: float, speed: float, interval: float = 0.0) -> bool:
        """True if the guard holds: tripped now (``tilt`` rad, ``speed`` rad/s, the next check
        ``interval`` s away) or before. Off (limit 0): only a latched trip holds."""
        if self.tripped or not self.enabled:
            return self.tripped
        ahead = max(self.horizon, interval)
        predicted = tilt + speed * ahead
        if math.isfinite(predicted) and predicted < self.limit:
            return False
        if math.isfinite(predicted):
            self.reason = (f"end effector tilt {math.degrees(tilt):.1f} deg at "
                           f"{math.degrees(speed):.0f} deg/s would reach "
                           f"{math.degrees(predicted):.1f} deg within {ahead * 1e3:.3g} ms "
                           f"(tilt_limit {math.degrees(self.limit):.1f} deg)")
        else:
            self.reason = (f"end effector tilt not finite (tilt {tilt}, speed {speed}; "
                           f"tilt_limit {math.degrees(self.limit):.1f} deg)")
        self.tripped = True
        self.trips += 1
        self.tilt_at_trip = tilt
        return True

    def clear(self) -> bool:
        """Clear the fault; True if it was tripped."""
        was = self.tripped
        self.tripped, self.reason, self.tilt_at_trip = False, "", None
        return was
