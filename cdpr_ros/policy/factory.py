"""A trained policy's controller, plain or residual, from its network, its SB3 zip or its
pickle-free export.

This module sits above :mod:`~cdpr_ros.policy.controller` and
:mod:`~cdpr_ros.policy.residual` and picks between them by the task's ``base``, so that
neither of the two imports the other's subclass or base class back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.control.network import PolicyNetwork
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.policy.controller import FastPolicy, PolicyController, config_from_entry, load_policy
from cdpr_ros.policy.file_format import load_policy_file
from cdpr_ros.policy.residual import ResidualPolicyController, gains_table
from cdpr_ros.rl.task import TaskConfig


def make_policy_controller(robot: RobotDescription, network: PolicyNetwork, config: TaskConfig,
                           name: str = "policy", model: Any = None,
                           base: Any = None) -> PolicyController:
    """The controller of a policy: plain, or a residual one on its ``base`` (a manifest
    entry's or a spec's description of the model-based controller under it)."""
    if config.base == "none":
        return PolicyController(robot, network, config, name=name, model=model)
    return ResidualPolicyController(robot, network, config, gains_table(base), name=name,
                                    model=model)


def policy_from_name(robot: RobotDescription, name_or_path: str,
                     directory: Path | None = None) -> PolicyController:
    """From the SB3 zip (unpickles it: training and offline evaluation only)."""
    model, entry = load_policy(name_or_path, directory)
    return make_policy_controller(robot, FastPolicy(model), config_from_entry(entry),
                                  name=entry["name"], model=model, base=entry.get("base"))


def policy_from_file(robot: RobotDescription, name_or_path: str,
                     trusted_manifest: Path | None = None,
                     runtime: str = "numpy") -> PolicyController:
    """From the pickle-free export, listed in the package's or the trusted manifest, run by
    numpy or (``runtime="onnxruntime"``) from its ONNX file."""
    loaded = load_policy_file(name_or_path, trusted_manifest, runtime)
    return make_policy_controller(robot, loaded.network, loaded.config, name=loaded.name,
                                  base=loaded.spec.get("base"))
