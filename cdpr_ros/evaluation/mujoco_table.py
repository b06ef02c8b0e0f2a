"""The MuJoCo table (``cdpr-eval mujoco-table``, issue #24 item 5): every controller in four
MuJoCo plants, from the point mass to the box on elastic cables, both protocols at 10 Hz.

Plants (:data:`CASES`): (a) the point mass of ``config/robot_cdpr4.yaml``; (b) the 10 cm box
with each cable tied to a top corner, over pulleys (``config/robot_cdpr4_box.yaml``); (c) (b)
with drum inertia and elastic, damped cables (``config/robot_cdpr4_box_elastic.yaml``); (d) (c)
with the true mass 20 % above the controllers' model and every command taking effect a fixed
20 ms after the state it was computed from. Each run records the box's tilt and the control
periods that end with a slack cable (:class:`~cdpr_ros.evaluation.protocols.BodyLog`); a run
that turns the box over (tilt > 90 deg) or loses it (1 m outside the workspace, where the run
stops) has failed, and the table says so with the number.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr_ros import progress
from cdpr_ros.control.base import Controller
from cdpr_ros.evaluation.experiments import TUNED_NOTE, available_controllers
from cdpr_ros.evaluation.protocols import (
    TURNED_OVER_DEG,
    PlantTask,
    plant_for,
    run_timed,
    run_waypoints,
)
from cdpr_ros.evaluation.reporting import markdown_table, millimetres, write_table
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.trajectories import (
    DEFAULT_PERIODS,
    PAPER_TRAJECTORIES,
    make_timed,
    waypoints,
)
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.rl.task import TaskConfig

BOX_CONTROLLER = "box_model_based"
"""The controller that models the box, run when :func:`make_controller` knows it."""
SPIRAL_POINTS = 60
LEFT_OUT = ("ppo", "ppo_discrete", "trpo", "ppo_track_slow")
"""Shipped policies the default table leaves out, to keep it within ~10 min of one core: the
three trained on the paper's fixed-target task (they lag any moving reference) and the one
trained at dt = 0.3 s (the table is at 10 Hz). ``--controllers`` runs them."""
PROTOCOLS = ("timed", "waypoint")


@dataclass(frozen=True)
class MujocoCase:
    """One plant of the table: its key, what it is, the robot YAML (name in ``config/``) and
    what the controllers do not know (mass error, a fixed command latency in s)."""

    key: str
    label: str
    robot: str
    realism: Realism = field(default_factory=Realism)
    latency: float = 0.0


CASES = (
    MujocoCase("a", "point mass", "cdpr4"),
    MujocoCase("b", "box, corner attachments, pulleys", "cdpr4_box"),
    MujocoCase("c", "(b) + drum inertia, elastic cables", "cdpr4_box_elastic"),
    MujocoCase("d", "(c) + mass +20 %, 20 ms latency", "cdpr4_box_elastic",
               Realism(mass_error=0.2), latency=0.02),
)
RUNS_PER_CONTROLLER = len(CASES) * len(PROTOCOLS) * len(PAPER_TRAJECTORIES)


def knows(name: str) -> bool:
    """Whether :func:`make_controller` builds ``name`` (for the box robot)."""
    try:
        make_controller(name, load_robot("cdpr4_box"), 0.1)
    except (PolicyError, ValueError, KeyError, FileNotFoundError):
        return False
    return True


def table_controllers(requested: list[str] | None = None) -> list[str]:
    """``requested``, or pid, model_based, every shipped policy but :data:`LEFT_OUT` and
    :data:`BOX_CONTROLLER` where it is known."""
    if requested:
        return requested
    names = [n for n in available_controllers() if n not in LEFT_OUT]
    return names + [BOX_CONTROLLER] if knows(BOX_CONTROLLER) else names


def _run(controller: Controller, robot: RobotDescription, case: MujocoCase, protocol: str,
         trajectory: str, spiral_points: int) -> dict[str, Any]:
    """One run's row (as :func:`~cdpr_ros.evaluation.runs.evaluate` writes it) at 10 Hz."""
    if protocol == "timed":
        period = DEFAULT_PERIODS[trajectory]
        timed = run_timed(controller, robot, make_timed(trajectory, period=period), 0.1,
                          "mujoco", realism=case.realism, latency=case.latency)
        return {"period_s": period, **timed.summary()}
    config = TaskConfig(dt=0.1, max_steps=32)  # PlantTask's: period, budget, tolerance
    task = PlantTask(plant_for(robot, "mujoco", config.physics_dt, case.realism, 1), robot,
                     config, case.latency)
    points = waypoints(trajectory, None if trajectory == "circle" else spiral_points)
    return run_waypoints(controller, robot, points, config, task=task).summary()


def failure(row: dict[str, Any]) -> str | None:
    """What went wrong in a run, with its number (None: nothing)."""
    if "error" in row:
        return f"raised {row['error']}"
    what = []
    if row.get("diverged_at_s") is not None:
        what.append(f"lost at {row['diverged_at_s']:.1f} s")
    if row.get("turned_over"):
        what.append(f"turned over ({row['tilt_max_deg']:.0f} deg)")
    return ", ".join(what) or None


def mujoco_table(out: Path, controllers: list[str], mode: str = "mujoco",
                 cases: tuple[MujocoCase, ...] = CASES,
                 trajectories: tuple[str, ...] = PAPER_TRAJECTORIES,
                 protocols: tuple[str, ...] = PROTOCOLS,
                 spiral_points: int = SPIRAL_POINTS) -> dict:
    """Both protocols at dt = 0.1 s for each of ``controllers`` in each of ``cases``; one row
    per (plant, protocol, controller, trajectory). Writes ``<out>/mujoco_table.{json,md}``
    (``mode`` is not used: every case is a MuJoCo plant)."""
    del mode
    rows: list[dict[str, Any]] = []
    for case in cases:
        robot = load_robot(case.robot)
        built: dict[str, Controller] = {}  # one per controller and plant (a run resets it)
        for protocol in protocols:
            for traj in trajectories:
                for name in controllers:
                    progress.update(doing=f"{name}, {traj}, {protocol}, MuJoCo ({case.key})")
                    if name not in built:
                        built[name] = make_controller(name, robot, 0.1)
                    ctrl = built[name]
                    head = {"plant": case.key, "protocol": protocol, "controller": name,
                            "trajectory": traj}
                    try:
                        row = {**head, **_run(ctrl, robot, case, protocol, traj, spiral_points)}
                    except ValueError as exc:  # numpy's LinAlgError too: a controller's
                        row = {**head, "error": f"{type(exc).__name__}: "
                                                f"{str(exc).splitlines()[0]}"}
                    progress.advance()
                    rows.append({**row, "failed": failure(row)})
    failed = [r for r in rows if r["failed"]]
    notes = [
        "Plants (MuJoCo, RK4 at 1 ms): " + "; ".join(
            f"({c.key}) {c.label}: config/robot_{c.robot}.yaml" for c in cases)
        + ". (d)'s mass error and latency are not in its YAML: the controllers keep the "
          "1 kg model; every command takes effect a fixed 20 ms into its period, the previous "
          "tensions held until then.",
        "Timed tracking at 10 Hz (circle in 10 s, spirals in 30 s, 2 s smooth start and stop, "
        "scored over the trajectory plus 2 s); waypoint protocol of the paper (up to 32 steps "
        f"per waypoint, circle of 20 points, spirals of {spiral_points} per segment; a step out "
        "of the workspace ends the waypoint and, unlike the paper's env, is not undone).",
        "Every run starts at rest at the trajectory's first point, a box at its static rest "
        "there (tensions mid-range; as a box held still hangs: cdpr_ros.evaluation."
        "box_tracking.start_orientation), a point upright; a controller "
        "sees the position and velocity and, if it reads them, the orientation and angular "
        "velocity (exact).",
        "Tilt: angle of the end effector's z axis from the vertical at the end of each control "
        "period (for the point mass, a body on which no cable has a moment). From rest: the "
        "box's angle to its static rest at its position (force and moment balanced against "
        "the weight, tensions nearest mid-range: where a box held still hangs); from moving "
        "rest (timed only): to the rest with the cables supplying m (a - g) for the "
        "reference's acceleration a, where a box that follows the reference without swinging "
        "hangs (four tensions set the force and one moment: the orientation is the geometry's, "
        "not the controller's). Slack: periods "
        "that end with a cable's real tension at the end effector 0 (with massless drums, a "
        "0 N command). Failed: turned over (tilt above "
        f"{TURNED_OVER_DEG:g} deg) or lost (1 m outside the workspace; the run stops there, "
        "and the waypoints not run count the error where it stopped).",
        f"{len(failed)} of {len(rows)} runs failed: " + ", ".join(
            f"({c.key}) {sum(r['plant'] == c.key for r in failed)}" for c in cases) + ".",
        TUNED_NOTE + " Policies as shipped (trained in the fine plant, point mass).",
    ]
    left_out = [n for n in LEFT_OUT if n not in controllers]
    if left_out:
        notes.append(f"Left out to keep the table within ~10 min of one core: "
                     f"{', '.join(left_out)} (trained on the paper's fixed-target task, or at "
                     f"dt = 0.3 s); `cdpr-eval mujoco-table --controllers ...` runs them.")
    result = {"protocol": "timed and waypoint", "dt": 0.1,
              "plants": {c.key: {"label": c.label, "robot": f"config/robot_{c.robot}.yaml",
                                 "mass_error": c.realism.mass_error, "latency_s": c.latency}
                         for c in cases},
              "rows": rows, "notes": notes}
    write_table(out / "mujoco_table", result, mujoco_table_markdown)
    return result


COLUMNS = [("controller", "controller"), ("trajectory", "trajectory"),
           ("rms_m", "RMS (mm)"), ("max_m", "max (mm)"), ("tilt_max_deg", "tilt max (deg)"),
           ("tilt_rms_deg", "tilt RMS (deg)"),
           ("rest_angle_max_deg", "from rest max (deg)"),
           ("moving_rest_angle_max_deg", "from moving rest max / RMS (deg)"),
           ("slack", "slack periods"), ("failed", "failed")]
DEGREE_KEYS = ("tilt_max_deg", "tilt_rms_deg", "rest_angle_max_deg")


def _degrees(value: Any) -> str:
    return "–" if value is None else f"{value:.1f}"


def _max_rms(high: float | None, rms: float | None) -> str:
    return "–" if high is None or rms is None else f"{high:.1f} / {rms:.2f}"


def mujoco_table_markdown(result: dict[str, Any]) -> str:
    """results/mujoco_table.md from its JSON: one table per plant and protocol."""
    parts = []
    for key, plant in result["plants"].items():
        for protocol in ("timed", "waypoint"):
            rows = [{**r, "slack": f"{r['slack_periods']} / {r['periods']}"
                     if "periods" in r else None, "moving_rest_angle_max_deg": _max_rms(
                         r.get("moving_rest_angle_max_deg"), r.get("moving_rest_angle_rms_deg"))}
                    for r in result["rows"] if r["plant"] == key and r["protocol"] == protocol]
            if not rows:
                continue
            title = (f"({key}) {plant['label']}: "
                     + ("timed tracking, 10 Hz" if protocol == "timed"
                        else "waypoint protocol, dt = 0.1 s"))
            parts.append(markdown_table(
                rows, COLUMNS, title,
                formats={"rms_m": millimetres, "max_m": millimetres,
                         **dict.fromkeys(DEGREE_KEYS, _degrees)}))
    head = "# MuJoCo plants: every controller, both protocols\n\n" + "\n".join(
        f"- {n}" for n in result["notes"]) + "\n\n"
    return head + "\n".join(p.replace("# ", "## ", 1) for p in parts)
