"""Training end to end (tiny budgets) and the learning-rate schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import config_dir
from cdpr_ros.policy.controller import load_policy
from cdpr_ros.policy.factory import policy_from_name
from cdpr_ros.rl.algorithms import ALGORITHMS, algorithm_class
from cdpr_ros.rl.schedules import cosine_warmup
from cdpr_ros.rl.training import TrainSpec, train


def test_cosine_warmup_matches_reference_formula():
    lr0, w = 1e-3, 0.01
    schedule = cosine_warmup(lr0)
    for d in (0.0, 0.005, 0.01, 0.3, 0.7, 1.0):
        want = lr0 * d / w if d < w else 0.1 * lr0 + 0.9 * lr0 * (
            1 + math.cos(math.pi * (d - w) / (1 - w))) / 2
        assert schedule(1 - d) == pytest.approx(want)
    assert schedule(0.0) == pytest.approx(0.1 * lr0)


@pytest.mark.parametrize("algo", ["trpo", "ppo_discrete", "td3", "ppo_track", "multirate"])
def test_tiny_training_saves_registers_and_loads(tmp_path, algo):
    name = "ppo_track" if algo == "multirate" else algo
    spec = TrainSpec.from_yaml(config_dir() / "train" / f"{name}.yaml")
    if algo == "multirate":
        spec.train_dts = [0.05, 0.1, 0.3]
    spec.n_envs = 8
    spec.name = f"tiny_{algo}"
    if algo == "td3":
        spec.hyperparams.update(learning_starts=100, buffer_size=5000)
    if spec.train_dts:
        spec.n_envs = 2 * len(spec.train_dts)
    entry = train(spec, tmp_path / "policies", tmp_path / "log", total_timesteps=1024,
                  progress=False)
    assert entry["steps"] >= 1024 and entry["algo"] == spec.algo
    assert (tmp_path / "log" / "monitor_main.monitor.csv").is_file()
    model, loaded = load_policy(f"tiny_{algo}", tmp_path / "policies")
    assert loaded["sha256"] == entry["sha256"]
    controller = policy_from_name(load_robot(), f"tiny_{algo}", tmp_path / "policies")
    from cdpr_ros.control.base import Setpoint, State

    t = controller.compute(State(np.zeros(3) + [0, 0, 1.0], np.zeros(3)),
                           Setpoint(np.array([0.1, 0.0, 1.0])), 0.1)
    assert t.shape == (4,)
    assert controller.config.dt_obs == bool(spec.train_dts)


def test_unknown_algorithm_rejected():
    with pytest.raises(ValueError, match="unknown algorithm"):
        TrainSpec(algo="a2c", name="x")


def test_every_algorithm_has_its_class_and_every_yaml_a_known_algorithm():
    from stable_baselines3.common.base_class import BaseAlgorithm

    for algo in ALGORITHMS:
        assert issubclass(algorithm_class(algo), BaseAlgorithm)
    assert algorithm_class("ppo_discrete") is algorithm_class("ppo")
    with pytest.raises(ValueError, match="unknown algorithm 'sac'"):
        algorithm_class("sac")
    for path in sorted((config_dir() / "train").glob("*.yaml")):
        assert TrainSpec.from_yaml(path).algo in ALGORITHMS, path.name
