"""The RL algorithms a policy is trained with, by the name the YAML and the manifest use.

``ppo_discrete`` is PPO on the discrete-action task. The classes are imported when asked for,
so that reading this module does not load torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

# name -> (module, class)
_CLASSES: dict[str, tuple[str, str]] = {
    "trpo": ("sb3_contrib", "TRPO"),
    "ppo": ("stable_baselines3", "PPO"),
    "ppo_discrete": ("stable_baselines3", "PPO"),
    "td3": ("stable_baselines3", "TD3"),
    "ddpg": ("stable_baselines3", "DDPG"),
}
ALGORITHMS: tuple[str, ...] = tuple(_CLASSES)
# Deterministic off-policy actors: the ones that explore through added action noise.
ACTION_NOISE_ALGORITHMS: tuple[str, ...] = ("td3", "ddpg")


def algorithm_class(algo: str) -> type[BaseAlgorithm]:
    """The SB3 / sb3-contrib class of ``algo``; ValueError for a name not in ALGORITHMS."""
    if algo not in _CLASSES:
        raise ValueError(f"unknown algorithm {algo!r}; expected one of {ALGORITHMS}")
    module, name = _CLASSES[algo]
    return cast("type[BaseAlgorithm]", getattr(importlib.import_module(module), name))
