"""Train SB3 / sb3-contrib policies on the batched CDPR VecEnv, from RL-Zoo-style YAML."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.plotting import pyplot
from cdpr_ros.rl.algorithms import ACTION_NOISE_ALGORITHMS, ALGORITHMS, algorithm_class
from cdpr_ros.rl.env import CDPRVecEnv, MultiRateVecEnv
from cdpr_ros.rl.manifest import register_policy
from cdpr_ros.rl.schedules import cosine_warmup
from cdpr_ros.rl.task import TaskConfig

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnv


@dataclass
class TrainSpec:
    """One training run, as read from ``config/train/<algo>.yaml``."""

    algo: str
    name: str
    seed: int = 0
    n_envs: int = 16
    total_timesteps: int = 100_000
    wall_time_limit_s: float | None = None
    lr0: float = 1e-3
    robot: str = "cdpr4"
    env: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    finetune: dict[str, Any] | None = None
    tolerance_curriculum: dict[str, float] | None = None
    action_noise: dict[str, float] | None = None
    reward_scale: float = 1.0
    train_dts: list[float] | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algo!r}; expected one of {ALGORITHMS}")
        if not self.reward_scale > 0:
            raise ValueError("reward_scale must be positive")
        if self.action_noise is not None and self.algo not in ACTION_NOISE_ALGORITHMS:
            raise ValueError(f"action_noise applies to {' and '.join(ACTION_NOISE_ALGORITHMS)} "
                             "only")

    @classmethod
    def from_yaml(cls, path: str | Path) -> TrainSpec:
        data = yaml.safe_load(Path(path).read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a YAML mapping")
        return cls(**data)


def _policy_kwargs(raw: dict[str, Any]) -> dict[str, Any]:
    import torch

    out = dict(raw)
    if "activation_fn" in out:
        out["activation_fn"] = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[out["activation_fn"]]
    return out


def make_model(spec: TrainSpec, env: VecEnv, lr0: float, device: str = "cpu") -> BaseAlgorithm:
    """Build the SB3 model of ``spec`` on ``env`` with the cosine-with-warm-up schedule."""
    extra: dict[str, Any] = {}
    if spec.action_noise is not None:
        from gymnasium.spaces import Box
        from stable_baselines3.common.noise import NormalActionNoise

        if not isinstance(env.action_space, Box):
            raise ValueError("action_noise needs continuous actions")
        n = env.action_space.shape[0]
        extra["action_noise"] = NormalActionNoise(
            np.zeros(n), np.full(n, float(spec.action_noise["sigma"])))
    return algorithm_class(spec.algo)(
        "MlpPolicy",
        env,
        learning_rate=cosine_warmup(lr0),
        seed=spec.seed,
        device=device,
        policy_kwargs=_policy_kwargs(spec.policy_kwargs) or None,
        verbose=0,
        **extra,
        **spec.hyperparams,
    )


def task_config(spec: TrainSpec, extra: dict[str, Any] | None = None) -> TaskConfig:
    options = dict(spec.env)
    if spec.algo == "ppo_discrete":
        options.setdefault("action_type", "discrete")
    if spec.train_dts:
        options["dt_obs"] = True
    options.update(extra or {})
    if isinstance(options.get("realism"), dict):  # the plant's imperfections in training
        from cdpr_ros.model.dynamics import Realism

        options["realism"] = Realism(**options["realism"])
    return TaskConfig(**options)


def make_env(spec: TrainSpec, robot: RobotDescription, config: TaskConfig, seed: int,
              monitor: Path) -> VecEnv:
    """The batched training env of ``spec`` (one rate, or ``train_dts``), monitored, with
    rewards multiplied by ``reward_scale`` above the monitor (which logs raw rewards)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

    venv: VecEnv
    if spec.train_dts:
        venv = MultiRateVecEnv(spec.n_envs, spec.train_dts, robot, config, seed=seed)
    else:
        venv = CDPRVecEnv(spec.n_envs, robot, config, seed=seed)
    env = VecMonitor(venv, filename=str(monitor))
    scale = spec.reward_scale
    if scale == 1.0:
        return env

    class ScaleReward(VecEnvWrapper):
        def reset(self) -> VecEnvObs:
            return self.venv.reset()

        def step_wait(self) -> VecEnvStepReturn:
            obs, reward, done, infos = self.venv.step_wait()
            return obs, reward * np.float32(scale), done, infos

    return ScaleReward(env)  # for off-policy critics: +10000 makes raw Q-values of order 1e4


def wall_time_callback(limit_s: float | None) -> BaseCallback:
    from stable_baselines3.common.callbacks import BaseCallback

    class WallTime(BaseCallback):
        def _on_training_start(self) -> None:
            self.t0 = time.monotonic()

        def _on_step(self) -> bool:
            return limit_s is None or time.monotonic() - self.t0 < limit_s

    return WallTime()


def tolerance_callback(curriculum: dict[str, float] | None, steps: int) -> BaseCallback:
    """Shrink the success tolerance geometrically from ``start`` to ``end`` (m) over the
    first ``fraction`` of the stage's steps, so the +10000 of a reached target is found early
    and then asked for at full precision. Driven by steps only, so a run is reproducible from
    its seed (the wall-time limit is only a safety stop)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Tolerance(BaseCallback):
        def _on_training_start(self) -> None:
            self.first = self.model.num_timesteps
            self.tasks = self.training_env.get_attr("tasks", [0])[0]

        def _on_step(self) -> bool:
            if curriculum is None:
                return True
            done = (self.model.num_timesteps - self.first) / steps
            x = min(1.0, done / curriculum.get("fraction", 0.5))
            tol = curriculum["start"] * (curriculum["end"] / curriculum["start"]) ** x
            for task in self.tasks:
                if abs(tol - task.config.tolerance) > 1e-6:
                    task.config = task.config.with_options(tolerance=tol)
            return True

    return Tolerance()


def _learn(model: BaseAlgorithm, steps: int, limit_s: float | None, progress: bool,
           curriculum: dict[str, float] | None = None) -> tuple[int, float]:
    from stable_baselines3.common.callbacks import CallbackList

    t0 = time.monotonic()
    start = model.num_timesteps
    callbacks = CallbackList([wall_time_callback(limit_s),
                              tolerance_callback(curriculum, steps)])
    model.learn(steps, callback=callbacks, progress_bar=progress, reset_num_timesteps=False)
    return model.num_timesteps - start, time.monotonic() - t0


def read_monitors(monitor_csvs: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """Episode rewards and lengths, in order, from VecMonitor CSVs (missing files skipped)."""
    rewards: list[float] = []
    lengths: list[int] = []
    for path in monitor_csvs:
        if not path.is_file():
            continue
        with path.open() as fh:
            fh.readline()  # JSON header line
            for row in csv.DictReader(fh):
                rewards.append(float(row["r"]))
                lengths.append(int(row["l"]))
    return np.array(rewards), np.array(lengths, dtype=np.int64)


def training_curve(monitor_csvs: list[Path], points: int = 40) -> list[dict[str, float]]:
    """The learning curve for the manifest: ``points`` windows of consecutive episodes, each
    with the env steps done at its end and its mean episode reward, length and reward per
    step."""
    rewards, lengths = read_monitors(monitor_csvs)
    if len(rewards) == 0:
        return []
    steps = np.cumsum(lengths)
    out = []
    for chunk in np.array_split(np.arange(len(rewards)), min(points, len(rewards))):
        r, n = rewards[chunk], lengths[chunk]
        out.append({"steps": int(steps[chunk[-1]]), "episode_reward": round(float(r.mean()), 4),
                    "episode_length": round(float(n.mean()), 2),
                    "reward_per_step": round(float(r.sum() / n.sum()), 5)})
    return out


def plot_training_curves(monitor_csvs: list[Path], out_png: Path, title: str) -> None:
    """Mean episode length and reward vs steps (the paper's Fig. 1) from VecMonitor CSVs."""
    rewards, lengths = read_monitors(monitor_csvs)
    if len(rewards) == 0:
        return
    steps = np.cumsum(lengths)
    window = max(1, len(rewards) // 200)
    kernel = np.ones(window) / window
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, values, label in ((axes[0], lengths, "mean episode length"),
                              (axes[1], rewards, "mean episode reward")):
        smooth = np.convolve(values, kernel, mode="valid")
        ax.plot(steps[window - 1:], smooth)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(True)
    fig.suptitle(title)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def train(
    spec: TrainSpec,
    out_dir: Path,
    log_dir: Path,
    total_timesteps: int | None = None,
    wall_time_limit_s: float | None = None,
    finetune: bool = True,
    progress: bool = True,
    threads: int = 1,
) -> dict[str, Any]:
    """Train ``spec``, save ``out_dir/<name>.zip`` and register it in the manifest."""
    import torch

    torch.set_num_threads(threads)
    robot = load_robot(spec.robot)
    log_dir.mkdir(parents=True, exist_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    steps = spec.total_timesteps if total_timesteps is None else total_timesteps
    limit = spec.wall_time_limit_s if wall_time_limit_s is None else wall_time_limit_s

    config = task_config(spec)
    env = make_env(spec, robot, config, spec.seed, log_dir / "monitor_main")
    model = make_model(spec, env, spec.lr0)
    done_steps, wall = _learn(model, steps, limit, progress, spec.tolerance_curriculum)
    stages = [{"stage": "main", "steps": done_steps, "wall_time_s": round(wall, 1),
               "env": config_to_dict(config), "tolerance_curriculum": spec.tolerance_curriculum}]
    csvs = [log_dir / "monitor_main.monitor.csv"]

    if finetune and spec.finetune and total_timesteps is None:
        ft = spec.finetune
        config = task_config(spec, ft.get("env"))
        ft_env = make_env(spec, robot, config, spec.seed + 1000, log_dir / "monitor_finetune")
        model.set_env(ft_env)
        model.learning_rate = cosine_warmup(float(ft.get("lr0", spec.lr0)))
        model._setup_lr_schedule()
        ft_steps, ft_wall = _learn(model, int(ft["total_timesteps"]),
                                   ft.get("wall_time_limit_s"), progress)
        stages.append({"stage": "finetune", "steps": ft_steps, "wall_time_s": round(ft_wall, 1),
                       "env": config_to_dict(config)})
        csvs.append(log_dir / "monitor_finetune.monitor.csv")

    zip_path = out_dir / f"{spec.name}.zip"
    model.save(zip_path)
    plot_training_curves(csvs, log_dir / "training_curves.png", f"{spec.name} ({spec.algo})")
    entry = register_policy(
        out_dir,
        name=spec.name,
        algo=spec.algo,
        zip_path=zip_path,
        model=model,
        robot=robot,
        config=task_config(spec),
        seed=spec.seed,
        stages=stages,
        hyperparams={"n_envs": spec.n_envs, "lr0": spec.lr0, **spec.hyperparams,
                     "policy_kwargs": spec.policy_kwargs, "action_noise": spec.action_noise,
                     "reward_scale": spec.reward_scale, "train_dts": spec.train_dts},
        base=base_description(task_config(spec)),
        curve=training_curve(csvs),
    )
    (log_dir / "train_summary.json").write_text(json.dumps(entry, indent=2))
    return entry


def base_description(config: TaskConfig) -> dict[str, Any] | None:
    """What the manifest records of a residual policy's base controller: its kind and the
    tuned table it was trained on (the policy runs on those gains wherever it is loaded)."""
    if config.base == "none":
        return None
    from dataclasses import asdict

    from cdpr_ros.control.gains import read_table
    from cdpr_ros.control.model_based import ModelBasedGains

    table = read_table(ModelBasedGains)
    return {"controller": config.base,
            "gains": {f"{dt:g}": asdict(g) for dt, g in sorted(table.items())}}


def config_to_dict(config: TaskConfig) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(config)
