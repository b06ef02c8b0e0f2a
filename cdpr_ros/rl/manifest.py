"""The policy manifest (``policies/manifest.json``): what each shipped zip is and expects."""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.paths import policies_dir
from cdpr_ros.rl.task import TaskConfig

MANIFEST = "manifest.json"


class PolicyError(RuntimeError):
    """A policy that cannot be used: missing, corrupt, or not what the manifest says."""


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def sha256_mismatch(path: Path, entry: Mapping[str, Any]) -> str | None:
    """Why ``path`` is not the file the manifest ``entry`` describes (missing, or another
    sha256), or None when it is."""
    if not path.is_file():
        return f"file {path} is missing"
    digest = sha256(path)
    if digest != entry.get("sha256"):
        return f"sha256 of {path} is {digest}, the manifest says {entry.get('sha256')}"
    return None


def code_version() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def read_manifest(directory: Path | None = None) -> dict[str, Any]:
    directory = policies_dir() if directory is None else directory
    path = directory / MANIFEST
    if not path.is_file():
        return {"policies": {}}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PolicyError(f"policy manifest {path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("policies"), dict):
        raise PolicyError(f"policy manifest {path} has no 'policies' mapping")
    return data


def write_manifest(directory: Path, data: dict[str, Any]) -> None:
    path = directory / MANIFEST
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def space_to_dict(space: Any) -> dict[str, Any]:
    import gymnasium as gym

    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "low": space.low.tolist(),
                "high": space.high.tolist()}
    if isinstance(space, gym.spaces.MultiDiscrete):
        return {"type": "MultiDiscrete", "nvec": space.nvec.tolist()}
    raise TypeError(f"unsupported space {space}")


def register_policy(
    directory: Path,
    *,
    name: str,
    algo: str,
    zip_path: Path,
    model: Any,
    robot: RobotDescription,
    config: TaskConfig,
    seed: int,
    stages: list[dict[str, Any]],
    hyperparams: dict[str, Any],
    base: dict[str, Any] | None = None,
    curve: list[dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Add or replace ``name`` in the manifest beside ``zip_path``; ``base`` describes the
    controller under a residual policy (its kind and gains table), ``curve`` the learning
    curve (:func:`cdpr_ros.rl.training.training_curve`)."""
    entry = {
        "file": zip_path.name,
        "algo": algo,
        "sha256": sha256(zip_path),
        "observation_space": space_to_dict(model.observation_space),
        "action_space": space_to_dict(model.action_space),
        "robot": robot.to_dict(),
        "env": {k: v for k, v in asdict(config).items() if k != "realism"},
        "integration_mode": config.mode,
        "dt": config.dt,
        "seed": seed,
        "steps": sum(s["steps"] for s in stages),
        "wall_time_s": round(sum(s["wall_time_s"] for s in stages), 1),
        "stages": stages,
        "hyperparams": hyperparams,
        "code_version": code_version(),
        "metrics": {},
    }
    if base is not None:
        entry["base"] = base
    if curve:
        entry["curve"] = curve
    data = read_manifest(directory)
    data["policies"][name] = entry
    write_manifest(directory, data)
    return entry
