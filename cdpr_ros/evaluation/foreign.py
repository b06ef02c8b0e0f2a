"""A foreign stable-baselines3 / sb3-contrib zip as a controller, for offline evaluation only.

``cdpr-eval foreign ZIP --algo trpo --obs 9 --action continuous --dt 0.1 --plant paper_exact``
evaluates a zip that no policy manifest lists (the authors' published models, for instance).
Its spaces are declared by the caller, not read from the zip, whose space objects are pickles
of another gymnasium version. Loading unpickles the zip's algorithm data (SB3's format), so it
is for a local file the user names on the command line, never for a node: the nodes load only
the pickle-free export (:mod:`cdpr_ros.policy.file_format`). Only the policy's weights are
read, so a zip without its optimizer state loads too, and so does the folder of an unzipped
one (``data`` and ``policy.pth``); inference is the numpy actor
(:class:`~cdpr_ros.policy.controller.FastPolicy`), as for the shipped policies.
"""

from __future__ import annotations

import hashlib
import io
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from cdpr_ros.model.dynamics import PLANT_MODES
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.policy.controller import FastPolicy, PolicyController
from cdpr_ros.rl.algorithms import ALGORITHMS, algorithm_class
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.rl.task import ActionType, CDPRTask, TaskConfig

# observation size -> its slots (build_observation's order)
OBSERVATION_LAYOUTS: dict[int, str] = {
    9: "position, velocity, target",
    12: "position, velocity, target, target velocity",
}
ACTION_TYPES: tuple[str, ...] = ("continuous", "discrete")
# Algorithm data a policy does not need; given here so that those pickles are never read.
_NOT_NEEDED = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
               "ep_success_buffer", "env", "tensorboard_log")


@dataclass(frozen=True)
class ForeignSpaces:
    """What a foreign zip's policy expects, as declared by its user.

    ``obs_dim``: 9 or 12 (:data:`OBSERVATION_LAYOUTS`); ``action``: ``continuous`` (Box(n) in
    [-1, 1] onto 0 to the maximum tension) or ``discrete`` (``levels`` evenly spaced tensions
    per cable); ``dt``: the control period (s); ``plant``: the integration mode to run in.
    """

    obs_dim: int
    action: str
    dt: float
    plant: str
    levels: int | None = None

    def __post_init__(self) -> None:
        if self.obs_dim not in OBSERVATION_LAYOUTS:
            raise ValueError(f"observation size must be one of {sorted(OBSERVATION_LAYOUTS)}, "
                             f"got {self.obs_dim}")
        if self.action not in ACTION_TYPES:
            raise ValueError(f"action must be one of {ACTION_TYPES}, got {self.action!r}")
        if self.action == "discrete" and (self.levels is None or self.levels < 2):
            raise ValueError(f"a discrete action needs levels >= 2, got {self.levels}")
        if self.action == "continuous" and self.levels is not None:
            raise ValueError("levels is for a discrete action only")
        if self.plant not in PLANT_MODES:
            raise ValueError(f"plant must be one of {PLANT_MODES}, got {self.plant!r}")

    def task_config(self) -> TaskConfig:
        return TaskConfig(dt=self.dt, mode=self.plant,
                          action_type=cast(ActionType, self.action),
                          discrete_levels=self.levels or 11,
                          target_velocity_obs=self.obs_dim == 12)


def _declared_spaces(robot: RobotDescription, config: TaskConfig) -> tuple[Any, Any]:
    import gymnasium as gym

    task = CDPRTask(robot, config, n=1)
    observation = gym.spaces.Box(task.obs_low, task.obs_high, dtype=np.float32)
    n = robot.n_cables
    if config.action_type == "discrete":
        return observation, gym.spaces.MultiDiscrete([config.discrete_levels] * n)
    return observation, gym.spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)


def _zero(_: float) -> float:
    return 0.0


def model_source(path: Path) -> io.BytesIO:
    """The bytes of the SB3 zip ``path``, or of a zip made in memory (fixed timestamps, sorted
    names) of the files of the unzipped model folder ``path``. PolicyError when neither."""
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.is_file())
        if not {"data", "policy.pth"} <= {f.name for f in files}:
            raise PolicyError(f"{path} is a folder without the files of an SB3 model "
                              f"(data, policy.pth)")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as zf:
            for f in files:
                zf.writestr(zipfile.ZipInfo(f.name, date_time=(1980, 1, 1, 0, 0, 0)),
                            f.read_bytes())
        buffer.seek(0)
        return buffer
    if not path.is_file():
        raise PolicyError(f"policy file not found: {path}")
    buffer = io.BytesIO(path.read_bytes())
    if not zipfile.is_zipfile(buffer):
        raise PolicyError(f"{path} is not a zip file (an SB3 model is saved as one)")
    buffer.seek(0)
    return buffer


def weights_sha256(path: Path) -> str:
    """sha256 of the policy weights (``policy.pth``) of the model at ``path``: the same for
    a zip, a re-zipped copy and the unzipped folder."""
    with zipfile.ZipFile(model_source(path)) as zf:
        try:
            return hashlib.sha256(zf.read("policy.pth")).hexdigest()
        except KeyError:
            raise PolicyError(f"{path} has no policy.pth (not an SB3 model)") from None


def load_foreign_model(path: Path, algo: str, robot: RobotDescription,
                       spaces: ForeignSpaces) -> Any:
    """The SB3 model in ``path`` (:func:`model_source`; its policy's weights, no optimizer, no
    replay buffer), with the declared spaces. PolicyError naming the file for anything that
    does not load."""
    from stable_baselines3.common.save_util import load_from_zip_file

    if algo not in ALGORITHMS:
        raise PolicyError(f"unknown algorithm {algo!r} for {path}; expected one of "
                          f"{ALGORITHMS}")
    source = model_source(path)
    observation, action = _declared_spaces(robot, spaces.task_config())
    custom: dict[str, Any] = {"observation_space": observation, "action_space": action,
                              "learning_rate": 0.0, "lr_schedule": _zero, "clip_range": _zero,
                              **dict.fromkeys(_NOT_NEEDED)}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy and SB3 deprecation notes on old pickles
            data, params, _ = load_from_zip_file(source, device="cpu", custom_objects=custom)
    except Exception as exc:  # a zip that is not an SB3 model fails in many ways
        raise PolicyError(f"cannot read {path} as an SB3 model: {exc}") from exc
    if not data or not params or "policy" not in params or "policy_class" not in data:
        raise PolicyError(f"{path} has no policy (not an SB3 model zip)")
    (data.get("policy_kwargs") or {}).pop("device", None)  # the saving machine's
    weights: Any = params["policy"]  # a state dict (SB3 types it as a tensor)
    try:
        model = algorithm_class(algo)(policy=data["policy_class"], env=None, device="cpu",
                                      _init_setup_model=False)  # type: ignore[call-arg]
        model.__dict__.update(data)
        model._setup_model()
        model.policy.load_state_dict(weights)
    except Exception as exc:
        raise PolicyError(
            f"{path} does not load as {algo} with the declared spaces ({spaces.obs_dim}-D "
            f"observation, {spaces.action} action"
            f"{f' of {spaces.levels} levels' if spaces.levels else ''}): {exc}") from exc
    return model


def load_foreign_controller(path: Path, algo: str, robot: RobotDescription,
                            spaces: ForeignSpaces, name: str | None = None) -> PolicyController:
    """A :class:`PolicyController` for the foreign zip ``path`` (see the module docstring)."""
    model = load_foreign_model(path, algo, robot, spaces)
    try:
        network = FastPolicy(model)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from exc
    return PolicyController(robot, network, spaces.task_config(), name=name or path.stem,
                            model=model)
