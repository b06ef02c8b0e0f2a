"""Tuned gains files: one table of gains per control period, one file per controller kind.

``config/<kind>_gains.yaml`` (``pid_gains.yaml``, ``model_based_gains.yaml``) holds
``{gains: {dt: {<the kind's gain fields>, tuning_cost_m}}, mode, note}``; :func:`save_gains`
writes it (``cdpr-eval tune --controller <kind>``), :func:`load_table` reads the entry of the
nearest tuned period as the kind's gains dataclass (:data:`GAIN_TYPES`). Every error about a bad
file names the file.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypeVar

import yaml

from cdpr_ros.control.model_based import ModelBasedGains
from cdpr_ros.control.pid import PIDGains
from cdpr_ros.paths import config_dir

GAIN_TYPES: dict[str, type] = {"pid": PIDGains, "model_based": ModelBasedGains}
"""Controller kind -> its gains dataclass (what a tuned table's entries hold)."""
NOTE = ("Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set of "
        "cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.")
GAIN_DECIMALS = 4  # a gains file stores floats rounded to this many decimals
G = TypeVar("G")


def kind_of(gains_type: type) -> str:
    for kind, known in GAIN_TYPES.items():
        if known is gains_type:
            return kind
    raise ValueError(f"no tuned-gains kind for {gains_type.__name__}; known: "
                     f"{', '.join(GAIN_TYPES)}")


def default_gains_file(kind: str = "pid") -> Path:
    """The package's tuned table of a controller kind: ``config/<kind>_gains.yaml``."""
    if kind not in GAIN_TYPES:
        raise ValueError(f"unknown controller kind {kind!r} for tuned gains; known: "
                         f"{', '.join(GAIN_TYPES)}")
    return config_dir() / f"{kind}_gains.yaml"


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


def load_table(gains_type: type[G], path: Path | None, dt: float) -> G:
    """Gains of ``gains_type`` for control period ``dt`` (s) from a tuned-gains YAML (the
    nearest tuned dt). ``path`` None means the package's table of that kind."""
    kind = kind_of(gains_type)
    path = default_gains_file(kind) if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{kind} gains file not found: {path} (run `cdpr-eval tune "
                                f"--controller {kind}`)")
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
        return gains_type(**{k: v for k, v in entry.items() if k != "tuning_cost_m"})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: gains for dt={best}: {exc}") from exc


def read_table(gains_type: type[G], path: Path | None = None) -> dict[float, G]:
    """Every entry of a tuned table (None: the package's table of ``gains_type``'s kind)."""
    kind = kind_of(gains_type)
    path = default_gains_file(kind) if path is None else Path(path)
    table = _read(path).get("gains") if path.is_file() else None
    if not table or not isinstance(table, dict):
        raise ValueError(f"{path}: no 'gains' table")
    return {float(dt): load_table(gains_type, path, float(dt)) for dt in table}


def load_gains(path: Path | None, dt: float) -> PIDGains:
    """PID gains for ``dt`` from ``path`` (None: the package's ``config/pid_gains.yaml``)."""
    return load_table(PIDGains, path, dt)


def _entry(gains: Any) -> dict[str, Any]:
    return {k: round(v, GAIN_DECIMALS) if isinstance(v, float) else v
            for k, v in dataclasses.asdict(gains).items()}


def save_gains(path: Path, table: dict[float, tuple[Any, float]], mode: str) -> None:
    """Write ``{gains: {dt: {...}}}`` (merging with what the file already holds); the entries
    are the fields of each gains dataclass, floats rounded to :data:`GAIN_DECIMALS`."""
    data = _read(path) if path.is_file() else {}
    gains = data.get("gains") or {}
    if not isinstance(gains, dict):
        raise ValueError(f"{path}: 'gains' must be a mapping")
    for dt, (g, cost) in sorted(table.items()):
        gains[float(dt)] = {**_entry(g), "tuning_cost_m": round(cost, 6)}
    data["gains"] = dict(sorted(gains.items()))
    data["mode"] = mode
    data["note"] = NOTE
    path.write_text(yaml.safe_dump(data, sort_keys=False))
