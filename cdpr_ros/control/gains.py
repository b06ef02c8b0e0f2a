"""The tuned PID gains file (``config/pid_gains.yaml``): one table of gains per control period.

``{gains: {dt: {kp, ki, kd, gravity_ff, mapping, accel_ff, i_limit, tuning_cost_m}}, mode,
note}``; :func:`save_gains` writes it (``cdpr-eval tune``), :func:`load_gains` reads the entry
of the nearest tuned period. Every error about a bad file names the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cdpr_ros.control.pid import PIDGains
from cdpr_ros.paths import config_dir

GAINS_FILE = "pid_gains.yaml"
NOTE = ("Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set of "
        "cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.")


def default_gains_file() -> Path:
    return config_dir() / GAINS_FILE


def _read(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping with a 'gains' table")
    return data


def load_gains(path: Path | None, dt: float) -> PIDGains:
    """Gains for control period ``dt`` (s) from a tuned-gains YAML (the nearest tuned dt).

    ``path`` None means the package's ``config/pid_gains.yaml``.
    """
    path = default_gains_file() if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"PID gains file not found: {path} (run `cdpr-eval tune`)")
    table = _read(path).get("gains")
    if not table or not isinstance(table, dict):
        raise ValueError(f"{path}: no 'gains' table")
    try:
        best = min(table, key=lambda key: abs(float(key) - dt))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: the keys of 'gains' must be control periods in s: "
                         f"{exc}") from exc
    entry = table[best]
    if not isinstance(entry, dict):
        raise ValueError(f"{path}: gains for dt={best} must be a mapping, got {entry!r}")
    try:
        return PIDGains(**{k: v for k, v in entry.items() if k != "tuning_cost_m"})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: gains for dt={best}: {exc}") from exc


def save_gains(path: Path, table: dict[float, tuple[PIDGains, float]], mode: str) -> None:
    """Write ``{gains: {dt: {...}}}`` (merging with what the file already holds)."""
    data = _read(path) if path.is_file() else {}
    gains = data.get("gains") or {}
    if not isinstance(gains, dict):
        raise ValueError(f"{path}: 'gains' must be a mapping")
    for dt, (g, cost) in sorted(table.items()):
        gains[float(dt)] = {"kp": round(g.kp, 4), "ki": round(g.ki, 4), "kd": round(g.kd, 4),
                            "gravity_ff": g.gravity_ff, "mapping": g.mapping,
                            "accel_ff": g.accel_ff, "i_limit": g.i_limit,
                            "tuning_cost_m": round(cost, 6)}
    data["gains"] = dict(sorted(gains.items()))
    data["mode"] = mode
    data["note"] = NOTE
    path.write_text(yaml.safe_dump(data, sort_keys=False))
