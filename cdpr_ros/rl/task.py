"""The reaching task of the paper, batched over N robots (shared by the env and the VecEnv).

Per step (REFERENCE.md): reward ``50 (d_before - d_after) / D + 5 (1 - d_after / D) - 5`` with
``D`` the diagonal of the position bounds; ``+10000`` and termination when the end effector
is within ``tolerance`` of the target on every axis; termination without updating the state
(and without the ``-5``) when a step would leave the bounds; truncation is checked before the
step counter increments, so an episode lasts at most ``max_steps + 1`` steps, as in the
authors' code.

With ``mode="paper_exact"`` (:mod:`cdpr_ros.model.dynamics`) the task also does what the
authors' env does with its float32 state vector: the target is stored as float32 once a step
has updated the state, and the position bounds are compared as float32; a step that both
reaches the target and leaves the bounds counts as reached and updates the state (their env
checks the target first). :meth:`CDPRTask.set_state` keeps the Jacobian of where the last
step ended, as their evaluation does when it sets a start state; :meth:`CDPRTask.reset` moves
it, as their ``reset`` does. (Their env also maps actions to tensions in float32; that moves
their models' RMS by < 1e-7 m and is not modelled: the mapping is the controller's.)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from cdpr_ros.model.dynamics import PLANT_MODES, Plant, Realism
from cdpr_ros.model.kinematics import sample_feasible
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.waypoints import within_tolerance

if TYPE_CHECKING:
    from cdpr_ros.model.mujoco_plant import MujocoPlant

TASK_PLANTS: tuple[str, ...] = (*PLANT_MODES, "mujoco")
"""What ``mode`` may name: :data:`cdpr_ros.model.plants.ALL_PLANTS`, without importing MuJoCo
where the point-mass plants are all a task needs."""

RESIDUAL_OBS_DIM = 21
"""Observation of a residual policy without the period (:mod:`cdpr_ros.rl.residual_task`)."""

ActionType = Literal["continuous", "discrete"]
TargetSampling = Literal["reachable", "paper"]
TaskKind = Literal["reach", "track"]
BaseController = Literal["none", "model_based"]


@dataclass(frozen=True)
class TaskConfig:
    """Options of the reaching task. Defaults: the paper's task in the fine-physics sim.

    ``mode`` names the plant (:data:`TASK_PLANTS`): a point mass (``fine``, ``paper``,
    ``paper_exact``), or ``mujoco``, the MuJoCo model built from the robot description's
    mechanics (its end effector, attachments and transmission; a point mass without them).

    ``out_of_bounds_penalty`` (0 in the paper) is subtracted on a step that leaves the bounds:
    with the paper's reward, leaving the box ends the per-step cost and is the best thing a
    policy that has not yet found the target can do; a penalty above the worst episode's
    accumulated cost removes that incentive (used for training, not for scoring).

    ``task: track`` (:mod:`cdpr_ros.rl.tracking_task`) replaces the paper's fixed targets with a
    reference moving in time. ``target_error_gain`` ``k`` puts ``k (target - position)`` in the
    observation's target slot instead of the target itself (a tracking policy needs millimetre
    resolution of the error). ``dt_obs`` appends the control period (s) to the observation, for
    a policy trained at several rates. ``max_latency`` (training only, 0 in the paper) holds the
    previous command for a random ``U(0, max_latency)`` seconds of each period before the new
    one, as a real graph does (states arrive at their own rate, DDS takes its time).
    ``mass_range`` ``r`` (training only, 0 in the paper) gives each episode's plant a true mass
    of the model's times ``U(1 - r, 1 + r)``, drawn at its start (domain randomisation: the
    controller keeps the model's mass).

    ``base: model_based`` (tracking only) makes the policy a residual one
    (:mod:`cdpr_ros.rl.residual_task`): the model-based controller computes the tensions and
    the policy's 3-D action adds up to ``residual_accel`` m/s^2 per axis to the acceleration
    it asks for; the observation is the residual one (21-D, one more with ``dt_obs``). With
    ``residual_dt_ref`` the bound shrinks as ``(residual_dt_ref / dt)^2`` at periods above it
    (:func:`cdpr_ros.rl.residual_task.residual_gain`).

    ``precision_bonus`` (0 in the paper) in [0, 1) scales the success reward by
    ``1 - precision_bonus * d / (sqrt(3) tolerance)``: a target entered at its centre earns the
    full reward, one entered at a corner of the tolerance box ``1 - precision_bonus`` of it.
    The paper's protocol scores the error at the first step inside the box, so this asks the
    policy for what is scored (training only).
    """

    task: TaskKind = "reach"
    dt: float = 0.1
    mode: str = "fine"
    physics_dt: float = 1e-3
    max_steps: int = 32
    tolerance: float = 0.01
    success_reward: float = 10000.0
    precision_bonus: float = 0.0
    out_of_bounds_penalty: float = 0.0
    action_type: ActionType = "continuous"
    discrete_levels: int = 11
    target_velocity_obs: bool = False
    target_error_gain: float | None = None
    dt_obs: bool = False
    target_sampling: TargetSampling = "reachable"
    curriculum_radius: float | None = None
    initial_speed: float = 0.0
    track_max_speed: float = 0.6
    track_error_scale: float = 0.002
    max_latency: float = 0.0
    mass_range: float = 0.0
    base: BaseController = "none"
    residual_accel: float = 2.0
    residual_dt_ref: float | None = None
    realism: Realism = field(default_factory=Realism)

    def __post_init__(self) -> None:
        if self.task not in ("reach", "track"):
            raise ValueError(f"task must be 'reach' or 'track', got {self.task!r}")
        if self.task == "track" and not self.target_velocity_obs:
            raise ValueError("task 'track' needs target_velocity_obs: true (12-D observation)")
        if self.target_error_gain is not None and not self.target_error_gain > 0:
            raise ValueError("target_error_gain must be positive or None")
        if not self.track_max_speed >= 0 or not self.track_error_scale > 0:
            raise ValueError("track_max_speed must be >= 0 and track_error_scale > 0")
        if not 0.0 <= self.max_latency < self.dt:
            raise ValueError("max_latency must be in [0, dt)")
        if self.base not in ("none", "model_based"):
            raise ValueError(f"base must be 'none' or 'model_based', got {self.base!r}")
        if self.base != "none" and (self.task != "track" or self.action_type != "continuous"):
            raise ValueError("a residual policy (base: model_based) needs task 'track' and "
                             "continuous actions")
        if not (isinstance(self.residual_accel, (int, float)) and self.residual_accel > 0):
            raise ValueError(f"residual_accel must be > 0 m/s^2, got {self.residual_accel!r}")
        if self.residual_dt_ref is not None and not self.residual_dt_ref > 0:
            raise ValueError(f"residual_dt_ref must be > 0 s or None, got "
                             f"{self.residual_dt_ref!r}")
        if not 0.0 <= self.mass_range < 0.9:
            raise ValueError(f"mass_range must be in [0, 0.9), got {self.mass_range}")
        if not 0 < self.dt <= 2.0:
            raise ValueError(f"dt must be in (0, 2] s, got {self.dt}")
        if self.mode not in TASK_PLANTS:
            raise ValueError(f"mode must be one of {TASK_PLANTS}, got {self.mode!r}")
        if self.action_type not in ("continuous", "discrete"):
            raise ValueError(f"action_type must be 'continuous' or 'discrete', got "
                             f"{self.action_type!r}")
        if self.target_sampling not in ("reachable", "paper"):
            raise ValueError(f"target_sampling must be 'reachable' or 'paper', got "
                             f"{self.target_sampling!r}")
        if self.discrete_levels < 2:
            raise ValueError("discrete_levels must be >= 2")
        if self.max_steps < 1:
            raise ValueError("max_steps must be >= 1")
        if not self.tolerance > 0:
            raise ValueError("tolerance must be positive")
        if not 0.0 <= self.precision_bonus < 1.0:
            raise ValueError("precision_bonus must be in [0, 1)")
        if self.curriculum_radius is not None and not self.curriculum_radius > 0:
            raise ValueError("curriculum_radius must be positive or None")
        if not self.initial_speed >= 0:
            raise ValueError("initial_speed must be >= 0")

    def with_options(self, **changes: Any) -> TaskConfig:
        return replace(self, **changes)

    @property
    def obs_dim(self) -> int:
        if self.base != "none":
            return RESIDUAL_OBS_DIM + int(self.dt_obs)
        return (12 if self.target_velocity_obs else 9) + int(self.dt_obs)


def actions_to_tensions(robot: RobotDescription, config: TaskConfig,
                        actions: np.ndarray) -> np.ndarray:
    """Map actions (..., n) to tensions (N): Box [-1, 1] linearly onto the tension range, or
    level indices 0..levels-1 onto evenly spaced tensions."""
    lo, hi = robot.tension_min, robot.tension_max
    a = np.asarray(actions, dtype=np.float64)
    if config.action_type == "discrete":
        return lo + (hi - lo) * a / (config.discrete_levels - 1)
    return lo + (hi - lo) * (np.clip(a, -1.0, 1.0) + 1.0) / 2.0


def build_observation(robot: RobotDescription, config: TaskConfig, position: np.ndarray,
                      velocity: np.ndarray, target: np.ndarray,
                      target_velocity: np.ndarray | None = None,
                      dt: float | None = None) -> np.ndarray:
    """The policy input (..., 9), (..., 12) or one more with ``dt_obs``, float32: position,
    velocity (saturated at the observation bounds, +-max_speed), target (or
    ``target_error_gain * (target - position)``), [target velocity], [control period ``dt``,
    default ``config.dt``]."""
    vmax = robot.max_speed
    if config.target_error_gain is not None:
        target = config.target_error_gain * (np.asarray(target) - position)
    parts = [position, np.clip(velocity, -vmax, vmax), target]
    if config.target_velocity_obs:
        tv = np.zeros_like(target) if target_velocity is None else target_velocity
        parts.append(np.clip(tv, -vmax, vmax))
    if config.dt_obs:
        parts.append(np.full(np.shape(position)[:-1] + (1,), config.dt if dt is None else dt))
    return np.concatenate(parts, axis=-1).astype(np.float32)


class CDPRTask:
    """N independent episodes of the reaching task over one batched plant: a point-mass
    :class:`Plant`, or with ``mode="mujoco"`` a :class:`~cdpr_ros.model.mujoco_plant.MujocoPlant`
    of the robot description's mechanics (``make_plant``)."""

    def __init__(
        self,
        robot: RobotDescription,
        config: TaskConfig | None = None,
        n: int = 1,
        seed: int | None = None,
    ) -> None:
        self.robot = robot
        self.config = config or TaskConfig()
        self.n = n
        self.rng = np.random.default_rng(seed)
        self.plant: Plant | MujocoPlant
        plant_seed = None if seed is None else seed + 1
        if self.config.mode == "mujoco":
            from cdpr_ros.model.plants import make_plant

            self.plant = make_plant(robot, n, "mujoco", self.config.physics_dt,
                                    self.config.realism, seed=plant_seed)
        else:
            self.plant = Plant(robot, n, self.config.mode, self.config.physics_dt,
                               self.config.realism, seed=plant_seed)
        self.target = np.zeros((n, 3))
        self.target_velocity = np.zeros((n, 3))
        self.steps = np.zeros(n, dtype=np.int64)
        self.diagonal = robot.workspace.diagonal
        self.obs_low, self.obs_high = self._obs_bounds()
        self.exact = self.config.mode == "paper_exact"
        ws = robot.workspace
        # the bounds a step is checked against (paper_exact: float32, as the authors' are)
        self.bounds = ((ws.low.astype(np.float32).astype(np.float64),
                        ws.high.astype(np.float32).astype(np.float64)) if self.exact
                       else (ws.low, ws.high))
        # paper_exact: whether the state is stored as float32 (a step has updated it since
        # set_state); a target set then is stored as float32 too
        self.stored32 = np.zeros(n, dtype=bool)

    # ----------------------------------------------------------------- spaces
    def _obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ws, tb, vmax = self.robot.workspace, self.robot.target_box, self.robot.max_speed
        t_low, t_high = tb.low, tb.high
        if self.config.target_error_gain is not None:
            k = self.config.target_error_gain
            t_low, t_high = k * (tb.low - ws.high), k * (tb.high - ws.low)
        low = [ws.low, np.full(3, -vmax), t_low]
        high = [ws.high, np.full(3, vmax), t_high]
        if self.config.target_velocity_obs:
            low.append(np.full(3, -vmax))
            high.append(np.full(3, vmax))
        if self.config.dt_obs:
            low.append(np.zeros(1))
            high.append(np.full(1, 2.0))
        return np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32)

    def action_to_tensions(self, actions: np.ndarray) -> np.ndarray:
        return actions_to_tensions(self.robot, self.config, actions)

    # ------------------------------------------------------------- sampling
    def _sample_points(self, k: int) -> np.ndarray:
        """Inside the bounds and holdable at rest, or the paper's uniform target box."""
        if self.config.target_sampling == "paper":
            tb = self.robot.target_box
            return self.rng.uniform(tb.low, tb.high, (k, 3))
        return sample_feasible(self.robot, self.rng, k)

    def reset(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes (all, or where ``mask``) from :meth:`_draw_episodes`."""
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        if len(idx) == 0:
            return self.observation()
        start, velocity, target, target_velocity = self._draw_episodes(idx)
        full_mask = np.zeros(self.n, dtype=bool)
        full_mask[idx] = True
        pos = np.zeros((self.n, 3))
        vel = np.zeros((self.n, 3))
        pos[idx], vel[idx] = start, velocity
        if self.exact:  # the authors' reset builds a float32 state (their J at its position)
            pos, vel, target = (_float32(pos), _float32(vel), _float32(target))
            self.stored32[idx] = True
        self.plant.reset(pos, vel, full_mask)
        if self.config.mass_range:  # drawn after the episodes: without it the stream is as before
            r = self.config.mass_range
            self.plant.scale_mass(self.rng.uniform(1.0 - r, 1.0 + r, len(idx)), full_mask)
        self.target[idx] = target
        self.target_velocity[idx] = target_velocity
        self.steps[idx] = 0
        return self.observation()

    def _draw_episodes(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """Start position, start velocity, target and target velocity (k, 3) of new episodes
        for robots ``idx``: random start and target, at rest unless ``initial_speed``."""
        k = len(idx)
        cfg, ws = self.config, self.robot.workspace
        target = self._sample_points(k)
        if cfg.curriculum_radius is None:
            start = self._sample_points(k)
        else:
            offset = self.rng.normal(size=(k, 3))
            offset *= (cfg.curriculum_radius * self.rng.uniform(0, 1, (k, 1)) ** (1 / 3)
                       / np.linalg.norm(offset, axis=1, keepdims=True))
            start = np.clip(np.clip(target, ws.low, ws.high) + offset, ws.low, ws.high)
        velocity = self.rng.uniform(-cfg.initial_speed, cfg.initial_speed, (k, 3))
        return start, velocity, target, np.zeros((k, 3))

    def set_state(self, position: np.ndarray, velocity: np.ndarray | None = None,
                  target: np.ndarray | None = None, mask: np.ndarray | None = None,
                  keep_jacobian: bool | None = None) -> None:
        """Place robots and targets explicitly (evaluation). ``keep_jacobian`` (default: in
        paper_exact mode) leaves the Jacobian where the last step ended, as the authors'
        evaluation does; the state is taken as given (float64) until a step stores it."""
        keep = self.exact if keep_jacobian is None else keep_jacobian
        self.plant.reset(position, velocity, mask, keep_jacobian=keep)
        idx = slice(None) if mask is None else mask
        self.stored32[idx] = False
        if target is not None:
            self.set_target(target, mask=mask)
        self.steps[idx] = 0

    def set_target(self, target: np.ndarray, target_velocity: np.ndarray | None = None,
                   mask: np.ndarray | None = None) -> None:
        idx = slice(None) if mask is None else mask
        target = np.broadcast_to(np.asarray(target, dtype=np.float64), (self.n, 3))
        if self.exact:  # written into the authors' state vector: float32 once it is one
            target = np.where(self.stored32[:, None], _float32(target), target)
        self.target[idx] = target[idx]
        tv = np.zeros(3) if target_velocity is None else target_velocity
        self.target_velocity[idx] = np.broadcast_to(
            np.asarray(tv, dtype=np.float64), (self.n, 3))[idx]

    # ---------------------------------------------------------------- steps
    def _advance(self, tensions: np.ndarray,
                 latency: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """One control period of the plant: the tensions it held before for ``latency`` s,
        then ``tensions``. Returns the positions reached (N, 3; paper_exact: before float32
        storage) and where they are out of the bounds. There the step is undone, as in the
        paper's env: position, velocity, Jacobian position and the applied tensions are put
        back as they were, so that ``plant.applied`` stays the tensions that brought the robot
        where it is (what the waypoint protocol counts as saturated, what the env reports in
        ``info["tensions"]``, what latency holds first). In paper_exact mode a step that
        reaches the target is not out of bounds (the authors' env checks the target first).
        On the MuJoCo plant the whole state is put back (orientation, drums, cables too)."""
        plant = self.plant
        if not isinstance(plant, Plant):
            return self._advance_body(plant, tensions, latency)
        old_p, old_v, old_j, old_applied = (plant.position.copy(), plant.velocity.copy(),
                                            plant.jacobian_position.copy(),
                                            plant.applied.copy())
        if latency > 0.0:
            plant.step(plant.applied.copy(), latency)
        plant.step(tensions, self.config.dt - latency)
        position = plant.jacobian_position.copy() if self.exact else plant.position.copy()
        low, high = self.bounds
        out = ~np.all((position >= low) & (position <= high), axis=-1)
        if self.exact:
            out &= ~within_tolerance(position, self.target, self.config.tolerance)
        if np.any(out):
            undo = out[:, None]
            plant.position = np.where(undo, old_p, plant.position)
            plant.velocity = np.where(undo, old_v, plant.velocity)
            plant.jacobian_position = np.where(undo, old_j, plant.jacobian_position)
            plant.applied = np.where(undo, old_applied, plant.applied)
        if self.exact:  # the authors' env rebuilds its float32 state on every kept step
            self.stored32 |= ~out
        return position, out

    def _advance_body(self, plant: MujocoPlant, tensions: np.ndarray,
                      latency: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_advance` on the MuJoCo plant: a step out of bounds restores the saved state."""
        saved = plant.save_state()
        if latency > 0.0:
            plant.step(plant.applied.copy(), latency)
        plant.step(tensions, self.config.dt - latency)
        position = plant.position.copy()
        low, high = self.bounds
        out = ~np.all((position >= low) & (position <= high), axis=-1)
        if np.any(out):
            plant.restore_state(saved, out)
        return position, out

    def observation(self) -> np.ndarray:
        p, v = self.plant.observe()
        return build_observation(self.robot, self.config, p, v, self.target,
                                 self.target_velocity)

    def step_tensions(self, tensions: np.ndarray) -> tuple[np.ndarray, ...]:
        """Advance every robot one control period; returns obs, reward, terminated, truncated,
        reached, out_of_bounds (arrays over the N robots)."""
        cfg = self.config
        truncated = self.steps >= cfg.max_steps
        d_before = np.linalg.norm(self.plant.position - self.target, axis=1)
        new_p, out = self._advance(tensions)
        self.steps += 1
        d_after = np.linalg.norm(new_p - self.target, axis=1)
        reward = 50.0 * (d_before - d_after) / self.diagonal + 5.0 * (1.0 - d_after / self.diagonal)
        reward = np.where(out, reward - cfg.out_of_bounds_penalty, reward - 5.0)
        reached = ~out & within_tolerance(new_p, self.target, cfg.tolerance)
        bonus = cfg.success_reward * (
            1.0 - cfg.precision_bonus * d_after / (np.sqrt(3.0) * cfg.tolerance))
        reward = reward + np.where(reached, bonus, 0.0)
        terminated = reached | out
        if self.exact:  # the target is part of the float32 state from now on
            self.target = np.where(self.stored32[:, None], _float32(self.target), self.target)
        return self.observation(), reward, terminated, truncated & ~terminated, reached, out


def _float32(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to float32, as float64."""
    return np.asarray(values).astype(np.float32).astype(np.float64)
