"""A residual policy on the model-based controller, as a :class:`Controller` (one robot).

The loop of :class:`~cdpr_ros.rl.residual_task.ResidualTrackingTask` for a robot that is not
simulated in batch: the model-based controller with the gains the policy was trained on (the
entry of the control period nearest ``dt``), the policy's action scaled to a residual
acceleration, and the disturbance measured between two computes. The first compute after
:meth:`reset` sees no disturbance and no last action, as an episode's first step does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.control.network import PolicyNetwork
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.policy.controller import PolicyController
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.rl.residual_task import disturbance, residual_gain, residual_observation
from cdpr_ros.rl.task import TaskConfig


def gains_table(base: Any) -> dict[float, ModelBasedGains]:
    """The base's gains table from a manifest entry's or a spec's ``base`` (PolicyError if
    it is not one)."""
    if not isinstance(base, Mapping) or base.get("controller") != "model_based":
        raise PolicyError(f"a residual policy needs base {{controller: model_based, gains}}, "
                          f"got {base!r}")
    raw = base.get("gains")
    if not isinstance(raw, Mapping) or not raw:
        raise PolicyError("a residual policy's base has no gains table")
    try:
        return {float(dt): ModelBasedGains(**fields) for dt, fields in raw.items()}
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"a residual policy's base gains are not model-based gains: "
                          f"{exc}") from exc


class ResidualPolicyController(PolicyController):
    """Model-based tensions corrected by a trained residual policy (``config.base``)."""

    def __init__(self, robot: RobotDescription, network: PolicyNetwork, config: TaskConfig,
                 gains: Mapping[float, ModelBasedGains], name: str = "policy",
                 model: Any = None) -> None:
        super().__init__(robot, network, config, name=name, model=model)
        if config.base != "model_based":
            raise PolicyError(f"policy {name!r} is not a residual policy (base "
                              f"{config.base!r})")
        if network.action_dim != 3:
            raise PolicyError(f"a residual policy acts in 3 axes, {name!r} has "
                              f"{network.action_dim} actions")
        self.gains = dict(gains)
        self.base: ModelBasedController | None = None
        self.base_dt: float | None = None
        self.reset()

    def reset(self) -> None:
        if self.base is not None:
            self.base.reset()
        self.previous_velocity: np.ndarray | None = None
        self.commanded_accel = np.zeros(3)
        self.last_action = np.zeros(3)

    def _base_for(self, dt: float) -> ModelBasedController:
        key = min(self.gains, key=lambda tuned: abs(tuned - dt))
        if self.base is None or self.base_dt != key:
            self.base = ModelBasedController(self.robot, self.gains[key])
            self.base_dt = key
        return self.base

    def observation(self, state: State, setpoint: Setpoint,
                    dt: float | None = None) -> np.ndarray:
        period = self.config.dt if dt is None else dt
        velocity = np.asarray(state.velocity, dtype=np.float64)
        if self.previous_velocity is None:
            measured = np.zeros(3)
        else:
            measured = disturbance(velocity, self.previous_velocity, period,
                                   self.commanded_accel)
        return residual_observation(self.config, np.asarray(state.position, dtype=np.float64),
                                    velocity, np.asarray(setpoint.position, dtype=np.float64),
                                    np.asarray(setpoint.velocity, dtype=np.float64),
                                    np.asarray(setpoint.acceleration, dtype=np.float64),
                                    measured, self.last_action, period)

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"control period must be positive, got {dt}")
        base = self._base_for(dt)
        action = np.clip(np.asarray(self.fast.single(self.observation(state, setpoint, dt)),
                                    dtype=np.float64), -1.0, 1.0)
        tensions = base.compute(state, setpoint, dt, residual_gain(self.config, dt) * action)
        self.previous_velocity = np.array(state.velocity, dtype=np.float64)
        self.commanded_accel = base.commanded_accel
        self.last_action = action
        return np.clip(tensions, self.robot.tension_min, self.robot.tension_max)
