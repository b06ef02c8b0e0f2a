"""Gymnasium environment ``CDPR4-v0`` and a native batched SB3 ``VecEnv``.

Both are views of one :class:`~cdpr_ros.rl.task.CDPRTask` (or its tracking variant): the env is
the N = 1 case, the VecEnv steps all N robots in one numpy call (no loop over sub-envs).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.rl.task import CDPRTask, TaskConfig
from cdpr_ros.rl.tasks import make_task

ENV_ID = "CDPR4-v0"


def make_spaces(task: CDPRTask) -> tuple[gym.spaces.Box, gym.spaces.Space]:
    obs_space = gym.spaces.Box(task.obs_low, task.obs_high, dtype=np.float32)
    n = task.robot.n_cables
    if task.config.base != "none":  # a residual acceleration per axis, not tensions
        return obs_space, gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    if task.config.action_type == "discrete":
        action_space: gym.spaces.Space = gym.spaces.MultiDiscrete(
            [task.config.discrete_levels] * n)
    else:
        action_space = gym.spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
    return obs_space, action_space


class CDPREnv(gym.Env[np.ndarray, np.ndarray]):
    """One robot reaching random targets (the paper's ``CDPR4_env``, with its flaws fixable).

    ``reset(options=...)`` accepts ``position``, ``velocity`` and ``target`` to place the robot.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        robot: RobotDescription | str | None = None,
        config: TaskConfig | None = None,
        **options: Any,
    ) -> None:
        super().__init__()
        robot = load_robot() if robot is None else robot
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        config = config or TaskConfig()
        if options:
            config = config.with_options(**options)
        self.task = make_task(self.robot, config, n=1)
        self.observation_space, self.action_space = make_spaces(self.task)

    @property
    def config(self) -> TaskConfig:
        return self.task.config

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.task.rng = np.random.default_rng(seed)
            self.task.plant.rng = np.random.default_rng(seed + 1)
        self.task.reset()
        if options:
            pos = options.get("position", self.task.plant.position[0])
            self.task.set_state(
                np.asarray(pos, dtype=np.float64)[None],
                None if options.get("velocity") is None
                else np.asarray(options["velocity"], dtype=np.float64)[None],
                None if options.get("target") is None
                else np.asarray(options["target"], dtype=np.float64)[None],
            )
        return self.task.observation()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        tensions = self.task.action_to_tensions(np.asarray(action)[None])
        obs, reward, terminated, truncated, reached, out = self.task.step_tensions(tensions)
        info = {"reached": bool(reached[0]), "out_of_bounds": bool(out[0]),
                "tensions": self.task.plant.applied[0].copy()}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


class _InProcessVecEnv(VecEnv):
    """What an SB3 VecEnv of robots stepped in this process answers about itself: attributes
    and methods are the VecEnv's own, shared by every index; nothing is wrapped or rendered."""

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs)
                for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


class CDPRVecEnv(_InProcessVecEnv):
    """N robots stepped in one batched call, auto-reset like SB3's VecEnvs."""

    def __init__(
        self,
        n_envs: int,
        robot: RobotDescription | str | None = None,
        config: TaskConfig | None = None,
        seed: int | None = None,
    ) -> None:
        robot = load_robot() if robot is None else robot
        self.robot = load_robot(robot) if isinstance(robot, str) else robot
        self.task = make_task(self.robot, config or TaskConfig(), n=n_envs, seed=seed)
        obs_space, action_space = make_spaces(self.task)
        self.render_mode = None
        super().__init__(n_envs, obs_space, action_space)
        self._actions: np.ndarray | None = None
        self._seed = seed

    @property
    def config(self) -> TaskConfig:
        return self.task.config

    @property
    def tasks(self) -> list[CDPRTask]:
        return [self.task]

    def reset(self) -> VecEnvObs:
        if self._seed is not None:
            self.task.rng = np.random.default_rng(self._seed)
            self.task.plant.rng = np.random.default_rng(self._seed + 1)
        self._reset_seeds()
        self._reset_options()
        return self.task.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() before step_async(): no actions to step with")
        actions = self._actions.reshape(self.num_envs, -1)
        obs, reward, terminated, truncated, reached, out = self.task.step_tensions(
            self.task.action_to_tensions(actions))
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if np.any(done):
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i])
                infos[i]["is_success"] = bool(reached[i])
            obs = self.task.reset(done)
        return obs, reward.astype(np.float32), done, infos

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]


class MultiRateVecEnv(_InProcessVecEnv):
    """One VecEnv over groups of robots run at different control periods (``dts``), the
    ``n_envs`` split evenly; the observation carries the period (``dt_obs``), so one policy
    learns every rate. Each group is a :class:`CDPRVecEnv`; steps and resets are per group.
    ``config.max_steps`` counts periods of ``config.dt``, so an episode lasts as long in
    seconds at every rate; ``config.max_latency`` is capped at half of each period."""

    def __init__(
        self,
        n_envs: int,
        dts: Sequence[float],
        robot: RobotDescription | str | None = None,
        config: TaskConfig | None = None,
        seed: int | None = None,
    ) -> None:
        if not dts:
            raise ValueError("dts must name at least one control period")
        if n_envs < len(dts):
            raise ValueError(f"need at least one env per rate: {n_envs} envs, {len(dts)} rates")
        config = (config or TaskConfig()).with_options(dt_obs=True)
        sizes = [n_envs // len(dts) + (i < n_envs % len(dts)) for i in range(len(dts))]
        self.groups = [
            CDPRVecEnv(size, robot, config.with_options(
                dt=float(dt), max_steps=max(1, round(config.max_steps * config.dt / dt)),
                max_latency=min(config.max_latency, 0.5 * dt)),
                None if seed is None else seed + 7919 * i)
            for i, (size, dt) in enumerate(zip(sizes, dts, strict=True))]
        self.bounds = np.cumsum([0] + sizes)
        self.render_mode = None
        first = self.groups[0]
        super().__init__(n_envs, first.observation_space, first.action_space)
        self._actions: np.ndarray | None = None

    @property
    def tasks(self) -> list[CDPRTask]:
        return [g.task for g in self.groups]

    def reset(self) -> VecEnvObs:
        return np.concatenate([g.reset() for g in self.groups])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() before step_async(): no actions to step with")
        parts = [g.step(self._actions[a:b])
                 for g, a, b in zip(self.groups, self.bounds[:-1], self.bounds[1:], strict=True)]
        obs, rewards, dones, infos = zip(*parts, strict=True)
        return (np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones),
                [info for group in infos for info in group])

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        return [None] * self.num_envs


def register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="cdpr_ros.rl.env:CDPREnv")


register()
