"""RL policy controller: a trained policy as a :class:`Controller`.

Two sources, one inference interface (:class:`~cdpr_ros.control.network.PolicyNetwork`), a
controller made from either by :mod:`cdpr_ros.policy.factory`:

- :func:`~cdpr_ros.policy.factory.policy_from_file`: the pickle-free export
  (:mod:`cdpr_ros.policy.file_format`), the only one the nodes load, run by numpy or by
  onnxruntime on its ONNX file (:mod:`cdpr_ros.policy.onnx_format`);
- :func:`~cdpr_ros.policy.factory.policy_from_name`: the stable-baselines3 / sb3-contrib
  zip, which unpickles code and is for training and offline evaluation only. Loading goes
  through the policy manifest (``policies/manifest.json``): a zip whose sha256 or spaces do
  not match its entry is refused. :class:`FastPolicy` copies the deterministic actor into
  numpy, with the same clipping / arg-max that ``predict(deterministic=True)`` applies
  (equality is tested).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.network import PolicyNetwork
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


class FastPolicy(PolicyNetwork):
    """The deterministic actor of an SB3 model as a :class:`PolicyNetwork` (float32)."""

    def __init__(self, model: Any) -> None:
        import gymnasium as gym
        import torch

        policy = model.policy
        layers: list[tuple[np.ndarray, np.ndarray]] = []
        activations: list[str | None] = []
        if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # TD3 / DDPG
            modules = list(policy.actor.mu)
            head = "squash"
        else:  # ActorCriticPolicy (PPO, TRPO)
            modules = list(policy.mlp_extractor.policy_net) + [policy.action_net]
            head = "clip"
        for module in modules:
            if isinstance(module, torch.nn.Linear):
                layers.append((module.weight.detach().numpy().T.astype(np.float32).copy(),
                               module.bias.detach().numpy().astype(np.float32).copy()))
                activations.append(None)
            elif isinstance(module, torch.nn.Tanh) and activations:
                activations[-1] = "tanh"
            elif isinstance(module, torch.nn.ReLU) and activations:
                activations[-1] = "relu"
            else:
                raise PolicyError(f"unsupported layer in policy: {module}")
        space = model.action_space
        if isinstance(space, gym.spaces.MultiDiscrete):
            super().__init__(layers, activations, "argmax", nvec=space.nvec)
        else:
            super().__init__(layers, activations, head, low=space.low, high=space.high)


class PolicyController:
    """Tensions from an RL policy, observation built exactly as the env builds it.

    ``network`` is the whole inference path; ``model`` (the SB3 object) is kept only when the
    policy came from a zip (offline tools), never for an exported file.
    """

    def __init__(self, robot: RobotDescription, network: PolicyNetwork, config: TaskConfig,
                 name: str = "policy", model: Any = None) -> None:
        self.robot = robot
        self.fast = network
        self.model = model
        self.config = config
        self.name = name
        if network.input_dim != config.obs_dim:
            raise PolicyError(f"policy expects {network.input_dim}-D observations, the task "
                              f"gives {config.obs_dim}-D")

    def reset(self) -> None:
        pass

    def observation(self, state: State, setpoint: Setpoint,
                    dt: float | None = None) -> np.ndarray:
        return build_observation(self.robot, self.config, np.asarray(state.position),
                                 np.asarray(state.velocity), np.asarray(setpoint.position),
                                 np.asarray(setpoint.velocity), dt)

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        if self.config.action_type != "discrete":
            return self._compute_point(state, setpoint, dt)
        action = self.fast.single(self.observation(state, setpoint, dt))
        return np.clip(actions_to_tensions(self.robot, self.config, action),
                       self.robot.tension_min, self.robot.tension_max)

    def _compute_point(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray:
        """:meth:`compute` for a Box policy with the observation written into a kept float32
        buffer from plain floats and the action mapped in plain floats: the same float64
        arithmetic, then the same float32 rounding, as ``build_observation`` and
        ``actions_to_tensions`` (bit for bit, tests/test_fast_paths.py)."""
        config, robot = self.config, self.robot
        obs = self.__dict__.get("_obs")
        if obs is None:
            obs = self.__dict__["_obs"] = np.empty(config.obs_dim, dtype=np.float32)
        p = np.asarray(state.position, dtype=np.float64).tolist()
        vmax = robot.max_speed
        values = list(p)
        values += [-vmax if x < -vmax else vmax if x > vmax else x
                   for x in np.asarray(state.velocity, dtype=np.float64).tolist()]
        target = np.asarray(setpoint.position, dtype=np.float64).tolist()
        gain = config.target_error_gain
        values += target if gain is None else [gain * (t - q) for t, q in zip(target, p,
                                                                           strict=True)]
        if config.target_velocity_obs:
            values += [-vmax if x < -vmax else vmax if x > vmax else x
                       for x in np.asarray(setpoint.velocity, dtype=np.float64).tolist()]
        if config.dt_obs:
            values.append(config.dt if dt is None else dt)
        obs[:] = values  # float64 -> float32, as astype
        lo, hi = robot.tension_min, robot.tension_max
        bounds = self.__dict__.get("_action_bounds")
        if bounds is None:  # the network's clip to its action space, in plain floats
            bounds = self.__dict__["_action_bounds"] = list(zip(
                np.asarray(self.fast.low, dtype=np.float32).tolist(),
                np.asarray(self.fast.high, dtype=np.float32).tolist(), strict=True))
        out = []
        for a, (low, high) in zip(self.fast.single(obs, clip=False).tolist(), bounds,
                                  strict=True):
            a = low if a < low else high if a > high else a
            a = -1.0 if a < -1.0 else 1.0 if a > 1.0 else a
            t = lo + (hi - lo) * (a + 1.0) / 2.0
            out.append(lo if t < lo else hi if t > hi else t)
        return np.array(out)
