"""Residual tracking task: a policy that corrects the model-based controller (base model_based).

The model-based controller (:mod:`cdpr_ros.control.model_based`) runs under every robot; the
policy's action ``a`` in [-1, 1]^3 adds ``residual_gain * a`` (m/s^2; :func:`residual_gain`)
to the acceleration the controller asks of the cables, before the wrench is distributed. An
all-zero policy is the model-based controller; the policy learns what the model does not know
(the true mass, the command latency, the plant) from what a controller on the robot can
measure.

Its observation (:func:`residual_observation`, :data:`RESIDUAL_LAYOUT`) is what the controller
knows at a control instant: the measured position; the position and velocity error to the
setpoint (scaled, as a tracking policy needs millimetres); the setpoint's velocity and
acceleration; the *disturbance*, the mean acceleration measured over the last period
(``(v_k - v_{k-1}) / dt``) minus the one commanded for it (zero in a perfectly modelled plant:
a wrong mass, a late command or another integrator show here first); the policy's own last
action; and, multi-rate, the period. The reward and references are those of
:class:`~cdpr_ros.rl.tracking_task.TrackingTask`.

:class:`~cdpr_ros.policy.residual.ResidualPolicyController` is the same loop for one
robot, on the same functions; the tests step both side by side.
"""

from __future__ import annotations

import numpy as np

from cdpr_ros.control.gains import load_table
from cdpr_ros.control.model_based import ModelBasedGains
from cdpr_ros.control.model_based_batch import BatchedModelBased
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.rl.task import RESIDUAL_OBS_DIM, TaskConfig
from cdpr_ros.rl.tracking_task import TrackingTask

POSITION_ERROR_GAIN = 100.0  # 1 cm of position error -> 1
VELOCITY_ERROR_GAIN = 10.0  # 10 cm/s of velocity error -> 1
DISTURBANCE_LIMIT = 10.0  # m/s^2: the measured disturbance is clipped to this
RESIDUAL_LAYOUT = ["position", "position_error_x100", "velocity_error_x10",
                   "target_velocity", "target_acceleration", "disturbance_accel",
                   "last_residual"]
assert 3 * len(RESIDUAL_LAYOUT) == RESIDUAL_OBS_DIM


def residual_observation(config: TaskConfig, position: np.ndarray, velocity: np.ndarray,
                         ref_position: np.ndarray, ref_velocity: np.ndarray,
                         ref_acceleration: np.ndarray, disturbance: np.ndarray,
                         last_action: np.ndarray, dt: float | None = None) -> np.ndarray:
    """The residual policy's input (..., 21), one more with ``dt_obs``, float32."""
    parts = [position, POSITION_ERROR_GAIN * (ref_position - position),
             VELOCITY_ERROR_GAIN * (ref_velocity - velocity), ref_velocity, ref_acceleration,
             np.clip(disturbance, -DISTURBANCE_LIMIT, DISTURBANCE_LIMIT), last_action]
    if config.dt_obs:
        parts.append(np.full(np.shape(position)[:-1] + (1,), config.dt if dt is None else dt))
    return np.concatenate(parts, axis=-1).astype(np.float32)


def disturbance(velocity: np.ndarray, previous_velocity: np.ndarray, dt: float,
                commanded_accel: np.ndarray) -> np.ndarray:
    """Mean measured acceleration over the last period minus the commanded one (m/s^2)."""
    return (velocity - previous_velocity) / dt - commanded_accel


def residual_gain(config: TaskConfig, dt: float) -> float:
    """m/s^2 per unit of action at control period ``dt``: ``residual_accel``, times
    ``(residual_dt_ref / dt)^2`` above ``residual_dt_ref``. A held acceleration error moves the
    mass by ``a dt^2 / 2`` in a period, so a policy's imprecision costs ``dt^2`` in position: the
    bound shrinks with it, keeping the position a unit of action can move per period."""
    ref = config.residual_dt_ref
    scale = 1.0 if ref is None or dt <= ref else (ref / dt) ** 2
    return config.residual_accel * scale


def base_gains(dt: float) -> ModelBasedGains:
    """The base controller's gains for ``dt``: the package's tuned table."""
    return load_table(ModelBasedGains, None, dt)


class ResidualTrackingTask(TrackingTask):
    """Tracking with tensions from the batched model-based controller plus the policy's
    residual acceleration. :meth:`action_to_tensions` runs the controller (it advances its
    integral and jerk memory, so it is called once per step, as the VecEnv does)."""

    def __init__(self, robot: RobotDescription, config: TaskConfig | None = None, n: int = 1,
                 seed: int | None = None, gains: ModelBasedGains | None = None) -> None:
        super().__init__(robot, config, n, seed)
        if self.config.base != "model_based":
            raise ValueError(f"ResidualTrackingTask needs base: model_based, got "
                             f"{self.config.base!r}")
        self.base = BatchedModelBased(robot, gains or base_gains(self.config.dt), n,
                                      self.config.dt)
        self.observed_position = np.zeros((n, 3))
        self.observed_velocity = np.zeros((n, 3))
        self.disturbance = np.zeros((n, 3))
        self.last_action = np.zeros((n, 3))

    def _obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ws, vmax = self.robot.workspace, self.robot.max_speed
        wide = np.full(3, 1e3)
        low = [ws.low - 1.0, -wide, -wide, np.full(3, -vmax), -wide,
               np.full(3, -DISTURBANCE_LIMIT), -np.ones(3)]
        high = [ws.high + 1.0, wide, wide, np.full(3, vmax), wide,
                np.full(3, DISTURBANCE_LIMIT), np.ones(3)]
        if self.config.dt_obs:
            low.append(np.zeros(1))
            high.append(np.full(1, 2.0))
        return np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32)

    def reset(self, mask: np.ndarray | None = None) -> np.ndarray:
        rows = np.ones(self.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        super().reset(mask)
        if np.any(rows):
            p, v = self.plant.observe()
            self.observed_position[rows] = p[rows]
            self.observed_velocity[rows] = v[rows]
            self.disturbance[rows] = 0.0
            self.last_action[rows] = 0.0
            self.base.reset(rows)
        return self.observation()

    def observation(self) -> np.ndarray:
        return residual_observation(self.config, self.observed_position,
                                    self.observed_velocity, self.target, self.target_velocity,
                                    self.references.acceleration(self.time), self.disturbance,
                                    self.last_action)

    def action_to_tensions(self, actions: np.ndarray) -> np.ndarray:
        action = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        tensions = self.base.compute(
            self.observed_position, self.observed_velocity, self.target, self.target_velocity,
            self.references.acceleration(self.time),
            residual_gain(self.config, self.config.dt) * action)
        self.last_action = action
        return tensions

    def _advance(self, tensions: np.ndarray,
                 latency: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        position, out = super()._advance(tensions, latency)
        p, v = self.plant.observe()
        self.disturbance = disturbance(v, self.observed_velocity, self.config.dt,
                                       self.base.commanded_accel)
        self.observed_position, self.observed_velocity = p, v
        return position, out
