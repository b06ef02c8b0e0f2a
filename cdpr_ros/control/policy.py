"""RL policy controller: a stable-baselines3 / sb3-contrib model as a :class:`Controller`.

Loading goes through the policy manifest (``policies/manifest.json``): a zip whose sha256 or
spaces do not match its entry is refused. Inference in the control loop does not use SB3's
``predict()``: :class:`FastPolicy` copies the deterministic actor (its Linear layers and
activations) into numpy and evaluates it directly, with the same clipping / arg-max that
``predict(deterministic=True)`` applies (equality is tested).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.paths import policies_dir
from cdpr_ros.rl.algorithms import algorithm_class
from cdpr_ros.rl.manifest import PolicyError, read_manifest, sha256_mismatch, space_to_dict
from cdpr_ros.rl.task import TaskConfig, actions_to_tensions, build_observation


def resolve_policy(name_or_path: str, directory: Path | None = None) -> tuple[Path, dict]:
    """Find a policy by manifest name (``trpo``) or by path to a zip beside a manifest."""
    path = Path(name_or_path)
    if path.suffix == ".zip" or path.parent != Path("."):
        if not path.is_file():
            raise PolicyError(f"policy file not found: {path}")
        manifest = read_manifest(path.parent)
        for name, entry in manifest["policies"].items():
            if entry.get("file") == path.name:
                return path, {"name": name, **entry}
        raise PolicyError(f"{path} is not listed in {path.parent / 'manifest.json'}")
    directory = policies_dir() if directory is None else directory
    manifest = read_manifest(directory)
    if name_or_path not in manifest["policies"]:
        known = ", ".join(sorted(manifest["policies"])) or "none"
        raise PolicyError(f"no policy named {name_or_path!r} in {directory} (known: {known})")
    entry = manifest["policies"][name_or_path]
    zip_path = directory / entry["file"]
    if not zip_path.is_file():
        raise PolicyError(f"policy {name_or_path!r}: file {zip_path} is missing")
    return zip_path, {"name": name_or_path, **entry}


def load_policy(name_or_path: str, directory: Path | None = None) -> tuple[Any, dict]:
    """Load and verify a policy: sha256, then observation/action spaces against the manifest."""
    zip_path, entry = resolve_policy(name_or_path, directory)
    mismatch = sha256_mismatch(zip_path, entry)
    if mismatch is not None:
        raise PolicyError(f"policy {entry['name']!r}: {mismatch}")
    if not zipfile.is_zipfile(zip_path):
        raise PolicyError(f"policy {entry['name']!r}: {zip_path} is not a zip file")
    try:
        algo = algorithm_class(entry["algo"])
    except ValueError as exc:
        raise PolicyError(f"policy {entry['name']!r}: {exc} (in the manifest)") from exc
    try:
        model = algo.load(zip_path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a bad zip
        raise PolicyError(f"policy {entry['name']!r}: cannot load {zip_path}: {exc}") from exc
    for key, space in (("observation_space", model.observation_space),
                       ("action_space", model.action_space)):
        if space_to_dict(space) != entry.get(key):
            raise PolicyError(f"policy {entry['name']!r}: {key} of the zip {space} does not "
                              f"match the manifest")
    return model, entry


def config_from_entry(entry: dict) -> TaskConfig:
    env = dict(entry.get("env", {}))
    return TaskConfig(**env)


class FastPolicy:
    """The deterministic actor of an SB3 model as numpy matrix products (float32)."""

    def __init__(self, model: Any) -> None:
        import gymnasium as gym
        import torch

        policy = model.policy
        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        self.activations: list[str | None] = []
        self.discrete: np.ndarray | None = None  # levels per action of a MultiDiscrete space
        self.low = self.high = np.zeros(0, dtype=np.float32)  # bounds of a Box space
        if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # TD3 / DDPG
            modules = list(policy.actor.mu)
            self.squash = True
        else:  # ActorCriticPolicy (PPO, TRPO)
            modules = list(policy.mlp_extractor.policy_net) + [policy.action_net]
            self.squash = False
        for module in modules:
            if isinstance(module, torch.nn.Linear):
                self.layers.append((module.weight.detach().numpy().T.astype(np.float32).copy(),
                                    module.bias.detach().numpy().astype(np.float32).copy()))
                self.activations.append(None)
            elif isinstance(module, torch.nn.Tanh):
                self.activations[-1] = "tanh"
            elif isinstance(module, torch.nn.ReLU):
                self.activations[-1] = "relu"
            else:
                raise PolicyError(f"unsupported layer in policy: {module}")
        space = model.action_space
        if isinstance(space, gym.spaces.MultiDiscrete):
            self.discrete = space.nvec.astype(np.int64)
        else:
            self.low, self.high = space.low.astype(np.float32), space.high.astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for (w, b), act in zip(self.layers, self.activations, strict=True):
            x = x @ w + b
            if act == "tanh":
                x = np.tanh(x)
            elif act == "relu":
                x = np.maximum(x, 0.0)
        if self.discrete is not None:
            splits = np.split(x, np.cumsum(self.discrete)[:-1], axis=-1)
            return np.stack([s.argmax(axis=-1) for s in splits], axis=-1)
        if self.squash:  # TD3 / DDPG actors end in tanh; predict() un-scales to the space
            return self.low + 0.5 * (x + 1.0) * (self.high - self.low)
        return np.clip(x, self.low, self.high)


class PolicyController:
    """Tensions from an RL policy, observation built exactly as the env builds it."""

    def __init__(self, robot: RobotDescription, model: Any, config: TaskConfig,
                 name: str = "policy") -> None:
        self.robot = robot
        self.model = model
        self.config = config
        self.name = name
        self.fast = FastPolicy(model)
        expected = model.observation_space.shape[0]
        if expected != config.obs_dim:
            raise PolicyError(f"policy expects {expected}-D observations, the task gives "
                              f"{config.obs_dim}-D")

    @classmethod
    def from_name(cls, robot: RobotDescription, name_or_path: str,
                  directory: Path | None = None) -> PolicyController:
        model, entry = load_policy(name_or_path, directory)
        return cls(robot, model, config_from_entry(entry), name=entry["name"])

    def reset(self) -> None:
        pass

    def observation(self, state: State, setpoint: Setpoint,
                    dt: float | None = None) -> np.ndarray:
        return build_observation(self.robot, self.config, np.asarray(state.position),
                                 np.asarray(state.velocity), np.asarray(setpoint.position),
                                 np.asarray(setpoint.velocity), dt)

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        action = self.fast(self.observation(state, setpoint, dt))
        return np.clip(actions_to_tensions(self.robot, self.config, action),
                       self.robot.tension_min, self.robot.tension_max)
