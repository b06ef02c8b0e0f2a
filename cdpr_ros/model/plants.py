"""Every plant by name: the point-mass ones (:mod:`cdpr_ros.model.dynamics`) and MuJoCo."""

from __future__ import annotations

from pathlib import Path

from cdpr_ros.model.dynamics import PLANT_MODES, Plant, Realism
from cdpr_ros.model.mujoco_mjcf import load_mjcf
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.robot import RobotDescription

# what ``mode`` / ``--plant`` / ``integration_mode`` may name
ALL_PLANTS: tuple[str, ...] = (*PLANT_MODES, "mujoco")

AnyPlant = Plant | MujocoPlant


def make_plant(robot: RobotDescription, n: int = 1, mode: str = "fine",
               physics_dt: float = 1e-3, realism: Realism | None = None,
               seed: int | None = None, mjcf: str | Path | None = None) -> AnyPlant:
    """``n`` robots of the plant ``mode``; ``mujoco`` builds its model from ``robot``, or
    loads a user's MJCF through the mapping YAML ``mjcf`` (:func:`load_mjcf`)."""
    if mode not in ALL_PLANTS:
        raise ValueError(f"plant must be one of {ALL_PLANTS}, got {mode!r}")
    if mjcf is not None and mode != "mujoco":
        raise ValueError(f"a MuJoCo model (mjcf={str(mjcf)!r}) needs plant 'mujoco', "
                         f"not {mode!r}")
    if mode != "mujoco":
        return Plant(robot, n, mode, physics_dt, realism, seed=seed)
    cable = None if mjcf is None else load_mjcf(mjcf, robot)
    return MujocoPlant(robot, n, physics_dt, realism, seed=seed, cable_model=cable)
