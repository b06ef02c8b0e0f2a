"""Evaluation runs: controllers by name, every controller on every paper trajectory in one
protocol, and the per-protocol tables and plots that ``cdpr-eval table`` writes."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cdpr_ros import progress
from cdpr_ros.control.base import Controller
from cdpr_ros.control.gains import load_gains, load_table
from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.evaluation.protocols import PlantTask, plant_for, run_timed, run_waypoints
from cdpr_ros.evaluation.reporting import markdown_table, plot_runs, write_table
from cdpr_ros.model.dynamics import PLANT_MODES, Realism
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import (
    DEFAULT_PERIODS,
    make_timed,
    waypoints,
)
from cdpr_ros.rl.task import TaskConfig

PROTOCOLS = ("waypoint", "timed")
GainsFiles = Path | Mapping[str, Path] | None
"""Tuned tables: a path is the PID's (as before), a mapping names one per controller kind
(``{"pid": ..., "model_based": ...}``); a kind not given reads its package table."""


def gains_file(gains: GainsFiles, kind: str) -> Path | None:
    if isinstance(gains, Mapping):
        return gains.get(kind)
    return gains if kind == "pid" else None


def make_controller(name: str, robot: RobotDescription, dt: float,
                    gains: GainsFiles = None) -> Controller:
    """``pid`` or ``model_based`` (tuned gains for ``dt``), or a policy name / zip path from
    the manifest."""
    if name == "pid":
        return PIDController(robot, load_gains(gains_file(gains, "pid"), dt))
    if name == "model_based":
        return ModelBasedController(
            robot, load_table(ModelBasedGains, gains_file(gains, "model_based"), dt))
    if name == "box_model_based":  # needs the orientation in the state (the MuJoCo plant)
        from cdpr_ros.control.box_model_based import BoxModelBasedController

        return BoxModelBasedController(robot)
    from cdpr_ros.policy.factory import policy_from_name

    return policy_from_name(robot, name)


def evaluate(controllers: list[str], trajectories: list[str], protocol: str, dt: float,
             mode: str, robot: RobotDescription, gains: GainsFiles = None,
             points: int | None = None, budget_s: float | None = None,
             periods: dict[str, float] | None = None,
             realism: Realism | None = None,
             max_latency: float = 0.0, mjcf: Path | None = None,
             latency: float = 0.0) -> tuple[dict, list[dict]]:
    """Run every controller on every trajectory; returns the table and the raw runs.

    ``budget_s`` is the waypoint protocol's time per waypoint in seconds (default 32 steps),
    so a sweep over ``dt`` keeps the same time budget. ``mode`` is any plant of
    :func:`~cdpr_ros.model.plants.make_plant` (``mjcf``: a user's MuJoCo model mapping); the
    MuJoCo plant runs the waypoint protocol on a :class:`PlantTask` and its rows carry the
    box's tilt and the slack periods. ``latency`` (s): a fixed command delay (fine, mujoco).
    """
    rows: list[dict[str, Any]] = []
    runs: list[dict[str, Any]] = []
    steps = 32 if budget_s is None else max(1, int(round(budget_s / dt)))
    task_mode = mode if mode in PLANT_MODES else "fine"  # a PlantTask's config: dt, budget
    config = TaskConfig(dt=dt, mode=task_mode, max_steps=steps, realism=realism or Realism())
    point_mass = mode in PLANT_MODES and mjcf is None
    if point_mass and latency and protocol == "waypoint":
        raise ValueError("a fixed latency in the waypoint protocol needs the mujoco plant")
    for traj in trajectories:
        for name in controllers:
            progress.update(doing=f"{name}, {traj}, {protocol}, dt {dt:g} s, {mode} plant")
            ctrl = make_controller(name, robot, dt, gains)
            if protocol == "waypoint":
                pts = waypoints(traj, points if traj != "circle" else None)
                task = None if point_mass else PlantTask(
                    plant_for(robot, mode, config.physics_dt, realism, 1, mjcf), robot, config,
                    latency)
                res = run_waypoints(ctrl, robot, pts, config, task=task)
                row = {"controller": name, "trajectory": traj, **res.summary()}
                runs.append({"label": name, "trajectory": traj, "reference": pts,
                             "actual": res.positions, "times": res.times,
                             "errors": res.errors})
            else:
                period = (periods or DEFAULT_PERIODS)[traj]
                timed = make_timed(traj, period=period)
                tres = run_timed(ctrl, robot, timed, dt, mode, realism=realism,
                                 max_latency=max_latency, mjcf=mjcf, latency=latency)
                row = {"controller": name, "trajectory": traj, "period_s": period,
                       **tres.summary()}
                runs.append({"label": name, "trajectory": traj, "reference": tres.references,
                             "actual": tres.positions, "times": tres.times,
                             "errors": tres.errors})
            rows.append(row)
            progress.advance()
    table = {"protocol": protocol, "dt": dt, "mode": mode,
             "steps_per_waypoint": steps if protocol == "waypoint" else None, "rows": rows}
    return table, runs


def table_columns(protocol: str) -> list[tuple[str, str]]:
    """(key, header) of each column of a protocol's table."""
    columns = [("controller", "controller"), ("trajectory", "trajectory"),
               ("rms_m", "RMS (m)"), ("max_m", "max (m)"), ("sim_time_s", "sim time (s)"),
               ("saturation_share", "saturated share")]
    if protocol == "timed":
        columns.insert(2, ("period_s", "period (s)"))
        columns.insert(6, ("time_to_complete_s", "complete at (s)"))
    return columns


def protocol_markdown(table: dict[str, Any]) -> str:
    """A protocol table's Markdown (``cdpr-eval table``'s ``<protocol>_table.md``)."""
    return markdown_table(table["rows"], table_columns(table["protocol"]),
                          f"{table['protocol']} protocol, dt = {table['dt']:g} s, "
                          f"{table['mode']} physics")


def write_protocol_table(out: Path, protocol: str, controllers: list[str],
                         trajectories: list[str], dt: float, mode: str,
                         robot: RobotDescription, gains: GainsFiles = None,
                         points: int | None = None, plots: bool = True,
                         mjcf: Path | None = None) -> Path:
    """Evaluate, write ``<out>/<protocol>_table.{md,json}`` (and one plot per trajectory,
    ``<out>/<protocol>_<trajectory>.png``); returns the Markdown table's path."""
    table, runs = evaluate(controllers, trajectories, protocol, dt, mode, robot, gains, points,
                           mjcf=mjcf)
    stem = out / f"{protocol}_table"
    write_table(stem, table, protocol_markdown)
    if plots:
        for traj in trajectories:
            plot_runs(out / f"{protocol}_{traj}.png",
                      [r for r in runs if r["trajectory"] == traj],
                      f"{traj}, {protocol} protocol, dt = {dt:g} s")
    return stem.with_suffix(".md")
