"""The policy manifest's metrics (``cdpr-eval metrics``): each shipped policy in the waypoint
protocol on the paper's three trajectories and in timed tracking on the circle, at 10 Hz.

The evaluation is deterministic, so the manifest holds the metrics unrounded and
``tests/test_policies.py`` reproduces them to 1e-9 m; it holds the policies to bars of the
problem (``tests/_bars.py``), not to these numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.evaluation.runs import evaluate
from cdpr_ros.model.robot import load_robot
from cdpr_ros.paths import policies_dir
from cdpr_ros.reference.trajectories import PAPER_TRAJECTORIES
from cdpr_ros.rl.manifest import read_manifest, write_manifest


def policy_runs(policy: str, mode: str = "fine") -> dict[str, dict[str, Any]]:
    """The rows behind the manifest's metrics of one policy (name or zip path), by metric
    name: the waypoint protocol on the three trajectories and timed tracking on the circle,
    at dt = 0.1 s (each row as :func:`~cdpr_ros.evaluation.runs.evaluate` writes it)."""
    robot = load_robot()
    waypoint, _ = evaluate([policy], list(PAPER_TRAJECTORIES), "waypoint", 0.1, mode, robot)
    timed, _ = evaluate([policy], ["circle"], "timed", 0.1, mode, robot)
    rows = {f"waypoint_{r['trajectory']}_rms_m": r for r in waypoint["rows"]}
    rows["timed_circle_rms_m"] = timed["rows"][0]
    return rows


def metrics_of(runs: dict[str, dict[str, Any]]) -> dict[str, float]:
    """The manifest's metrics from :func:`policy_runs`: each row's RMS (m), unrounded."""
    return {key: float(row["rms_m"]) for key, row in runs.items()}


def measure_metrics(policy: str, mode: str = "fine") -> dict[str, float]:
    """The manifest's metrics of one policy (name or zip path), in metres, unrounded."""
    return metrics_of(policy_runs(policy, mode))


def policy_metrics(out: Path, controllers: list[str], mode: str) -> dict:
    """Write the metrics of each of ``controllers`` that the manifest ships into it (an
    experiment of ``cdpr-eval``: ``out`` is unused; ``mode``: the plant)."""
    data = read_manifest()
    for name in [c for c in controllers if c in data["policies"]]:
        entry = data["policies"][name]
        entry["metrics"] = measure_metrics(name, mode)
        entry.pop("thresholds", None)  # once written from the metrics themselves
    write_manifest(policies_dir(), data)
    return data
