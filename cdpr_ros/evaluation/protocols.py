"""Evaluation protocols: the paper's waypoint protocol and time-synchronous tracking.

Both run any :class:`~cdpr_ros.control.base.Controller` on the same plant, limits and
budget. The waypoint protocol is the paper's (REFERENCE.md): start at waypoint 0 at rest; for
each next waypoint run until the task terminates (within tolerance on every axis, or out of
bounds) or ``max_steps`` pass; record ``|p - w_k|``; RMS over the errors with a leading 0.
Velocity is kept between waypoints. Timed tracking moves the reference in time at the control
period and scores ``|p(t) - p_ref(t)|`` at every control instant over a budget in seconds.

:func:`run_in_authors_order` is the waypoint protocol as the authors ran it (notebook 11 of
their repository), for the ``paper_exact`` plant: one env per model, first a hover test
(:func:`run_hover_test`), then the circle and the spirals in that order, each started where the
previous run left the Jacobian.

Every plant of :func:`cdpr_ros.model.plants.make_plant` runs both protocols (``mode``; the
MuJoCo plant from the robot description or a user's model, ``mjcf``). On a plant with a body
(MuJoCo) a run also records, at the end of each control period, the end effector's tilt and
whether any cable is slack (real tension 0 at the end effector): :class:`BodyLog`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.control.base import Controller, Setpoint, State
from cdpr_ros.evaluation.box_tracking import start_orientation
from cdpr_ros.model.box_statics import log_so3, rot_of_quat
from cdpr_ros.model.dynamics import Realism
from cdpr_ros.model.plants import AnyPlant, make_plant
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import TimedTrajectory
from cdpr_ros.reference.waypoints import WaypointSequencer, within_tolerance
from cdpr_ros.rl.task import CDPRTask, TaskConfig

TURNED_OVER_DEG = 90.0
"""A tilt above this (the box's top facing down) counts as turned over."""
LOST_MARGIN_M = 1.0
"""A run stops (diverged) once the end effector is this far outside the workspace."""


def measured(plant: Any) -> State:
    """What a controller sees of robot 0: the observed position and velocity, and on a plant
    with a body (MuJoCo) its orientation and angular velocity (as measured: exact)."""
    p, v = plant.observe()
    if not hasattr(plant, "orientation"):
        return State(p[0], v[0])
    return State(p[0], v[0], plant.orientation[0].copy(), plant.angular_velocity[0].copy())


class BodyLog:
    """Per control period, on a plant with a body: tilt (rad), whether a cable is slack and,
    for a box, its angle to the rest at its position (:class:`RestAngles`)."""

    def __init__(self, plant: Any, robot: RobotDescription) -> None:
        self.plant = plant
        self.active = hasattr(plant, "tilt") and hasattr(plant, "cable_tensions")
        self.low = robot.workspace.low - LOST_MARGIN_M
        self.high = robot.workspace.high + LOST_MARGIN_M
        self.tilts: list[float] = []
        self.slack: list[bool] = []
        self.lost_at: float | None = None
        self.rests = RestAngles(robot) if (
            self.active and not robot.mechanics.end_effector.is_point) else None

    def record(self, time: float, accel: np.ndarray | None = None) -> bool:
        """Log the period that ends at ``time`` (``accel``: the reference's acceleration
        then, for the moving rest; None: not known); False once the run has diverged (state
        not finite, or the end effector :data:`LOST_MARGIN_M` outside the workspace)."""
        if not self.active:
            return True
        p = self.plant.position[0]
        self.tilts.append(float(self.plant.tilt[0]))
        self.slack.append(bool(np.any(self.plant.cable_tensions[0] <= 0.0)))
        if self.lost_at is None and not (np.all(np.isfinite(p)) and np.all(p >= self.low)
                                         and np.all(p <= self.high)):
            self.lost_at = time
        if self.rests is not None and self.lost_at is None:
            self.rests.record(p, self.plant.orientation[0], accel)
        return self.lost_at is None

    def summary(self) -> dict[str, Any]:
        """Tilt (max, RMS, degrees), slack periods, turned over, diverged, the angles to the
        rests (a box; None where not measured) (empty: no body)."""
        if not self.active:
            return {}
        tilt = np.degrees(np.nan_to_num(np.array(self.tilts or [0.0]), nan=180.0))
        turned = np.flatnonzero(tilt > TURNED_OVER_DEG)
        rests = self.rests.summary() if self.rests is not None else RestAngles.NONE
        return {"tilt_max_deg": float(np.max(tilt)),
                "tilt_rms_deg": float(np.sqrt(np.mean(tilt**2))),
                "slack_periods": int(np.sum(self.slack)), "periods": len(self.slack),
                "turned_over": bool(len(turned)),
                "turned_over_period": int(turned[0]) + 1 if len(turned) else None,
                "diverged_at_s": self.lost_at, **rests}


class RestAngles:
    """The box's angle (deg) to two rests at its position each period: the **static** rest
    (force and moment balanced against the weight, as a box held still hangs) and, where the
    reference's acceleration ``a`` is known, the **moving** rest (balanced with the cables
    supplying ``m (a - g)``: where a box that follows the reference without swinging hangs;
    four tensions set the force and one moment, so the orientation is not the controller's
    to choose). Both as :meth:`~cdpr_ros.control.box_model_based.BoxModelBasedController.
    reference` computes them (tensions nearest mid-range, the MuJoCo model's cable paths over
    the pulleys), each started from the period before."""

    NONE = {"rest_angle_max_deg": None, "rest_angle_rms_deg": None,
            "moving_rest_angle_max_deg": None, "moving_rest_angle_rms_deg": None}

    def __init__(self, robot: RobotDescription) -> None:
        from cdpr_ros.control.box_model_based import BoxModelBasedController

        self.model = BoxModelBasedController(robot)
        self.static: list[float] = []
        self.moving: list[float] = []
        self._near: dict[str, np.ndarray | None] = {"static": None, "moving": None}

    def _angle(self, which: str, position: np.ndarray, rot: np.ndarray,
               accel: np.ndarray) -> float:
        start = self._near[which]
        if start is None:  # the first period: settle from upright as static_rest does
            start = np.eye(3)
            for _ in range(2):
                start = self.model.reference(position, accel, start)[0]
        rest = self.model.reference(position, accel, start)[0]
        self._near[which] = rest
        return float(np.degrees(np.linalg.norm(log_so3(rot @ rest.T))))

    def record(self, position: np.ndarray, orientation: np.ndarray,
               accel: np.ndarray | None) -> None:
        rot = rot_of_quat(orientation)
        self.static.append(self._angle("static", position, rot, np.zeros(3)))
        if accel is not None:
            self.moving.append(self._angle("moving", position, rot,
                                           np.asarray(accel, dtype=np.float64)))

    def summary(self) -> dict[str, float | None]:
        def stats(values: list[float]) -> tuple[float | None, float | None]:
            if not values:
                return None, None
            arr = np.array(values)
            return float(arr.max()), float(np.sqrt(np.mean(arr**2)))
        s_max, s_rms = stats(self.static)
        m_max, m_rms = stats(self.moving)
        return {"rest_angle_max_deg": s_max, "rest_angle_rms_deg": s_rms,
                "moving_rest_angle_max_deg": m_max, "moving_rest_angle_rms_deg": m_rms}


def reset_at_rest(plant: AnyPlant, robot: RobotDescription, position: np.ndarray,
                  velocity: np.ndarray) -> None:
    """Start ``plant`` at ``position``/``velocity``: a MuJoCo box at its static rest there, as
    a box that was held still hangs (an upright start would add a swing of up to the rest's
    tilt to every run), anything else as :meth:`reset` puts it."""
    quat = start_orientation(plant, robot, np.asarray(position)[0])
    if quat is None:
        plant.reset(position, velocity)
    else:
        plant.reset(position, velocity, orientation=quat)  # type: ignore[call-arg]


class _ErrorStats:
    """RMS and max of ``errors`` (m)."""

    errors: np.ndarray

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.errors**2)))

    @property
    def max(self) -> float:
        return float(np.max(self.errors))


@dataclass
class WaypointResult(_ErrorStats):
    errors: np.ndarray  # (K,), first element 0
    times: np.ndarray  # (K,), simulated time at which each error was recorded
    positions: np.ndarray  # (steps + 1, 3)
    reached: int
    steps: int
    dt: float
    saturated_steps: int
    body: dict[str, Any] = field(default_factory=dict)  # BodyLog.summary (MuJoCo)

    @property
    def sim_time_s(self) -> float:
        return self.steps * self.dt

    def summary(self) -> dict:
        return {"rms_m": self.rms, "max_m": self.max, "sim_time_s": self.sim_time_s,
                "reached": self.reached, "waypoints": len(self.errors) - 1,
                "saturation_share": self.saturated_steps / max(1, self.steps), **self.body}


@dataclass
class TimedResult(_ErrorStats):
    times: np.ndarray
    positions: np.ndarray
    references: np.ndarray
    dt: float
    duration: float
    tolerance: float
    saturated: np.ndarray = field(repr=False)
    body: dict[str, Any] = field(default_factory=dict)  # BodyLog.summary (MuJoCo)

    @property
    def errors(self) -> np.ndarray:  # type: ignore[override]
        return np.linalg.norm(self.positions - self.references, axis=1)

    @property
    def time_to_complete_s(self) -> float | None:
        """First time after the reference has ended that the robot is within tolerance of the
        final point and stays there for the rest of the budget (None if never)."""
        err = self.errors
        after = self.times >= self.duration - 1e-9
        ok = err <= self.tolerance
        for i in np.flatnonzero(after):
            if np.all(ok[i:]):
                return float(self.times[i])
        return None

    def summary(self) -> dict:
        return {"rms_m": self.rms, "max_m": self.max,
                "time_to_complete_s": self.time_to_complete_s,
                "saturation_share": float(np.mean(self.saturated)) if len(self.saturated) else 0.0,
                "sim_time_s": float(self.times[-1]), "steps": len(self.times) - 1, **self.body}


def _at_limit(robot: RobotDescription, tensions: np.ndarray) -> bool:
    return bool(np.any(tensions <= robot.tension_min + 1e-6)
                or np.any(tensions >= robot.tension_max - 1e-6))


class PlantTask:
    """The waypoint protocol's task on any one-robot plant (:func:`make_plant`: MuJoCo): a
    period ends the waypoint when the end effector is within tolerance of the target on every
    axis (reached) or outside the workspace (out of bounds). Unlike
    :class:`~cdpr_ros.rl.task.CDPRTask`, a step out of bounds is not undone (a MuJoCo state is
    more than position and velocity); ``latency`` (s, fixed) holds the previous tensions for
    that long at the start of each period."""

    n = 1

    def __init__(self, plant: AnyPlant, robot: RobotDescription, config: TaskConfig,
                 latency: float = 0.0) -> None:
        if not 0.0 <= latency < config.dt:
            raise ValueError(f"latency must be in [0, dt = {config.dt:g} s), got {latency}")
        self.plant, self.robot, self.config, self.latency = plant, robot, config, latency
        self.target = np.zeros((1, 3))

    def set_state(self, position: np.ndarray, velocity: np.ndarray,
                  target: np.ndarray | None = None) -> None:
        """At ``position``/``velocity``; a box at its static rest there (start_orientation)."""
        reset_at_rest(self.plant, self.robot, position, velocity)
        if target is not None:
            self.set_target(target)

    def set_target(self, target: np.ndarray) -> None:
        self.target = np.asarray(target, dtype=np.float64).reshape(1, 3)

    def step_tensions(self, tensions: np.ndarray) -> tuple[Any, ...]:
        """One period; returns (None, None, terminated, None, reached, out) as the task's."""
        if self.latency > 0.0:
            self.plant.step(self.plant.applied.copy(), self.latency)
        self.plant.step(tensions, self.config.dt - self.latency)
        p, ws = self.plant.position, self.robot.workspace
        out = ~np.all((p >= ws.low) & (p <= ws.high), axis=-1)
        reached = ~out & within_tolerance(p, self.target, self.config.tolerance)
        return None, None, reached | out, None, reached, out


def run_waypoints(
    controller: Controller,
    robot: RobotDescription,
    points: np.ndarray,
    config: TaskConfig | None = None,
    seed: int | None = 0,
    task: CDPRTask | PlantTask | None = None,
) -> WaypointResult:
    """The paper's waypoint protocol (``config.max_steps`` steps per waypoint), on ``task``
    (one robot) if given, so that a run starts where the run before left the plant (its
    Jacobian in paper_exact mode), else on a new one. On a :class:`PlantTask` of a plant with
    a body the result carries its :class:`BodyLog` summary; a run that diverges stops there
    (the waypoints not run count the error at that moment)."""
    config = config or TaskConfig()
    points = np.asarray(points, dtype=np.float64)
    # time in control steps; the task's termination (arrived or out of bounds) moves on
    sequencer = WaypointSequencer(points, config.tolerance, budget=config.max_steps)
    sequencer.restart(now=0)
    if task is None:
        task = CDPRTask(robot, config, n=1, seed=seed)
    elif task.n != 1 or task.config != config:
        raise ValueError("run_waypoints needs a one-robot task with the same config")
    task.set_state(points[0][None], np.zeros((1, 3)), target=sequencer.target[None])
    controller.reset()
    log = BodyLog(task.plant, robot)
    errors = [0.0]
    times = [0.0]
    positions = [task.plant.position[0].copy()]
    steps = reached = saturated = 0
    going = True
    while not sequencer.finished:
        target = sequencer.target
        task.set_target(target[None])
        setpoint = Setpoint(target)
        done, advanced = not going, False
        while not done:
            tensions = controller.compute(measured(task.plant), setpoint, config.dt)
            _, _, terminated, _, hit, _ = task.step_tensions(np.asarray(tensions)[None])
            steps += 1
            saturated += _at_limit(robot, task.plant.applied[0])
            positions.append(task.plant.position[0].copy())
            reached += int(hit[0])
            going = log.record(steps * config.dt)
            advanced = sequencer.update(steps, arrived=bool(terminated[0]))
            done = advanced or not going
        if not advanced:  # diverged: the waypoint is done with where the run stopped
            sequencer.update(steps, arrived=True)
        errors.append(float(np.linalg.norm(task.plant.position[0] - target)))
        times.append(steps * config.dt)
    return WaypointResult(np.array(errors), np.array(times), np.array(positions), reached, steps,
                          config.dt, saturated, log.summary())


# The authors' hover test (notebook 11, ``system``): from (0, 0, 1) at rest to (0, 0, 2), 499 steps.
HOVER_START = (0.0, 0.0, 1.0)
HOVER_TARGET = (0.0, 0.0, 2.0)
HOVER_STEPS = 499


def run_hover_test(controller: Controller, task: CDPRTask, start: tuple[float, ...] = HOVER_START,
                   target: tuple[float, ...] = HOVER_TARGET, steps: int = HOVER_STEPS) -> int:
    """The run the authors made with each model before its trajectories, on ``task``: from
    ``start`` at rest (the Jacobian there too, where their env was built) towards ``target``
    until the task terminates, then on for the rest of ``steps`` whatever happens, the first of
    those commands computed from an all-zero state and target (their loop passes an unfilled
    row of its state log). It matters for what follows only through where it leaves the
    Jacobian of the paper_exact plant. Returns the step that terminated the first phase."""
    zero = np.zeros(3)
    task.set_state(np.asarray(start)[None], np.zeros((1, 3)), target=np.asarray(target)[None],
                   keep_jacobian=False)
    controller.reset()
    dt = task.config.dt
    first_phase = steps
    for k in range(steps):
        if k == first_phase:
            state, setpoint = State(zero, zero), Setpoint(zero)
        else:
            p, v = task.plant.observe()
            state, setpoint = State(p[0], v[0]), Setpoint(task.target[0].copy())
        tensions = controller.compute(state, setpoint, dt)
        terminated = task.step_tensions(np.asarray(tensions)[None])[2]
        if first_phase == steps and terminated[0]:
            first_phase = k + 1
    return first_phase


def run_in_authors_order(
    controller: Controller,
    robot: RobotDescription,
    trajectories: dict[str, np.ndarray],
    config: TaskConfig | None = None,
    hover_test: bool = True,
) -> dict[str, WaypointResult]:
    """The waypoint protocol on ``trajectories`` (name -> points, run in that order) on one
    plant, after :func:`run_hover_test`: as the authors evaluated each model. In the
    ``paper_exact`` plant each trajectory's first step uses the Jacobian of where the run
    before it ended; in the others the order does not matter."""
    config = config or TaskConfig(mode="paper_exact")
    task = CDPRTask(robot, config, n=1, seed=0)
    if hover_test:
        run_hover_test(controller, task)
    return {name: run_waypoints(controller, robot, points, config, task=task)
            for name, points in trajectories.items()}


def run_timed(
    controller: Controller,
    robot: RobotDescription,
    trajectory: TimedTrajectory,
    dt: float = 0.1,
    mode: str = "fine",
    budget_s: float | None = None,
    settle_s: float = 2.0,
    tolerance: float = 0.01,
    physics_dt: float = 1e-3,
    realism: Realism | None = None,
    seed: int | None = 0,
    max_latency: float = 0.0,
    mjcf: Path | None = None,
    latency: float = 0.0,
) -> TimedResult:
    """Track ``trajectory`` in time for ``budget_s`` seconds (default: duration + settle), on
    the plant ``mode`` (:func:`~cdpr_ros.model.plants.make_plant`; ``mjcf``: a user's MuJoCo
    model mapping, ``mode="mujoco"`` only).

    ``max_latency`` (s, below ``dt``): each command takes effect a random ``U(0, max_latency)``
    after the state it was computed from (the plant holds the previous tensions until then,
    as the training task's latency does), drawn from a generator seeded with ``seed``;
    ``latency``: the same, a fixed delay. On a plant with a body (MuJoCo) the result carries
    its :class:`BodyLog` summary, and a run that diverges stops there.
    """
    for name, value in (("max_latency", max_latency), ("latency", latency)):
        if not 0.0 <= value < dt:
            raise ValueError(f"{name} must be in [0, dt = {dt:g} s), got {value}")
    if max_latency and latency:
        raise ValueError("give max_latency (random) or latency (fixed), not both")
    if (max_latency or latency) and (mode not in ("fine", "mujoco")
                                     or (realism is not None and realism.delay_steps)):
        raise ValueError("max_latency and latency are for the fine plant (or mujoco) without "
                         "delay_steps (the held part of a period is a step of its own)")
    budget = trajectory.duration + settle_s if budget_s is None else budget_s
    n_steps = int(round(budget / dt))
    plant = plant_for(robot, mode, physics_dt, realism, seed, mjcf)
    latencies = (np.random.default_rng(seed).uniform(0.0, max_latency, n_steps) if max_latency
                 else np.full(n_steps, latency))
    start = trajectory.sample(0.0)
    reset_at_rest(plant, robot, start.position[None], start.velocity[None])
    controller.reset()
    log = BodyLog(plant, robot)
    times = np.arange(n_steps + 1) * dt
    positions = np.empty((n_steps + 1, 3))
    refs = np.empty((n_steps + 1, 3))
    saturated = np.zeros(n_steps, dtype=bool)
    for k in range(n_steps + 1):
        ref = trajectory.sample(times[k])
        positions[k] = plant.position[0]
        refs[k] = ref.position
        going = log.record(times[k], ref.acceleration) if k else True
        if k == n_steps or not going:
            break
        cmd = controller.compute(measured(plant),
                                 Setpoint(ref.position, ref.velocity, ref.acceleration), dt)
        held = float(latencies[k])
        if held > 0.0:
            plant.step(plant.applied.copy(), held)
        plant.step(np.asarray(cmd)[None], dt - held)
        saturated[k] = _at_limit(robot, plant.applied[0])
    end = k + 1
    return TimedResult(times[:end], positions[:end], refs[:end], dt, trajectory.duration,
                       tolerance, saturated[:k], log.summary())


def plant_for(robot: RobotDescription, mode: str, physics_dt: float = 1e-3,
              realism: Realism | None = None, seed: int | None = 0,
              mjcf: Path | None = None) -> AnyPlant:
    """One robot of the plant ``mode`` (``mjcf``: a user's MuJoCo model mapping)."""
    return make_plant(robot, 1, mode, physics_dt, realism, seed=seed, mjcf=mjcf)
