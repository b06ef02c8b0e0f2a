"""Timed tracking on the MuJoCo plant with the end effector's orientation in the state.

:func:`run_box_timed` is :func:`cdpr_ros.evaluation.protocols.run_timed`'s loop on a
:class:`~cdpr_ros.model.mujoco_plant.MujocoPlant`, the state carrying the measured orientation
and angular velocity (what :class:`~cdpr_ros.control.box_model_based.BoxModelBasedController`
needs; the point-mass controllers ignore them), recording the box's tilt, its angle to the
static rest at the reference (:func:`cdpr_ros.model.box_statics.equilibrium`, rule ``mid``)
and the slack cables (real tension at the end effector below ``slack_n``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cdpr_ros.control.base import Controller, Setpoint, State
from cdpr_ros.model.box_statics import equilibrium, log_so3, quat_of, rot_of_quat
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.reference.trajectories import TimedTrajectory

SLACK_N = 0.01  # N: a cable whose real tension is below this is slack


@dataclass
class BoxRun:
    """What a run recorded, per control period (``n + 1`` samples)."""

    times: np.ndarray
    positions: np.ndarray
    references: np.ndarray
    tilt_deg: np.ndarray
    rest_angle_deg: np.ndarray  # angle between the box and the static rest at the reference
    steer_angle_deg: np.ndarray  # ... and the orientation the controller steered to (nan: none)
    slack: np.ndarray  # (n + 1, 4) bool
    duration: float

    def summary(self) -> dict[str, Any]:
        err = np.linalg.norm(self.positions - self.references, axis=1)
        moving = self.times <= self.duration
        return {"rms_mm": float(np.sqrt(np.mean(err[moving] ** 2)) * 1e3),
                "max_mm": float(err[moving].max() * 1e3),
                "tilt_max_deg": float(self.tilt_deg.max()),
                "tilt_rms_deg": float(np.sqrt(np.mean(self.tilt_deg**2))),
                "rest_angle_max_deg": float(self.rest_angle_deg.max()),
                "rest_angle_rms_deg": float(np.sqrt(np.mean(self.rest_angle_deg**2))),
                "steer_angle_max_deg": float(np.nanmax(self.steer_angle_deg)) if np.any(
                    np.isfinite(self.steer_angle_deg)) else None,
                "turned_over": bool(self.tilt_deg.max() > 90.0),
                "slack_samples": int(self.slack.any(axis=1).sum())}


def static_rest(robot: RobotDescription
                   ) -> Callable[[np.ndarray, np.ndarray], np.ndarray | None]:
    """``rest(position, near) -> rotation`` of the static rest (see :func:`run_box_timed`);
    None where there is none."""
    if not robot.mechanics.transmission.pulleys:
        def lines(position: np.ndarray, near: np.ndarray) -> np.ndarray | None:
            eq = equilibrium(robot, position, rule="mid", start=near)
            return None if eq is None else eq.rotation
        return lines
    from cdpr_ros.control.box_model_based import BoxModelBasedController

    model = BoxModelBasedController(robot, cable_paths="mujoco")

    def paths(position: np.ndarray, near: np.ndarray) -> np.ndarray | None:
        rot = near
        for _ in range(3):  # each call refines three times from where it starts
            rot = model.reference(position, np.zeros(3), rot)[0]
        return rot
    return paths


def run_box_timed(controller: Controller, robot: RobotDescription, trajectory: TimedTrajectory,
                  dt: float = 0.1, settle_s: float = 2.0, physics_dt: float = 1e-3,
                  start_at_rest: bool = True, rest_every: int = 1) -> BoxRun:
    """Track ``trajectory`` for its duration plus ``settle_s``; the box starts at the
    trajectory's start, at its static rest there (``start_at_rest``) or upright. The rest at
    the reference is computed every ``rest_every`` periods (held between): with straight
    cables :func:`equilibrium` (rule ``mid``); over pulleys, the rest with the cable paths of
    the MuJoCo model (:class:`~cdpr_ros.control.box_model_based.BoxModelBasedController`'s
    reference at zero acceleration: mid-range tensions, moments balanced on those paths)."""
    plant = MujocoPlant(robot, 1, physics_dt)
    start = trajectory.sample(0.0)
    rest_of = static_rest(robot)
    rest0 = rest_of(start.position, np.eye(3))
    quat0 = quat_of(rest0) if (start_at_rest and rest0 is not None) else None
    plant.reset(start.position[None], start.velocity[None], orientation=quat0)
    controller.reset()
    n = int(round((trajectory.duration + settle_s) / dt))
    times = np.arange(n + 1) * dt
    pos, refs = np.empty((n + 1, 3)), np.empty((n + 1, 3))
    tilt, angle, steer = np.empty(n + 1), np.empty(n + 1), np.full(n + 1, np.nan)
    slack = np.zeros((n + 1, robot.n_cables), dtype=bool)
    rest_rot = np.eye(3) if rest0 is None else rest0
    for k in range(n + 1):
        ref = trajectory.sample(times[k])
        pos[k], refs[k] = plant.position[0], ref.position
        rot = rot_of_quat(plant.orientation[0])
        if k % rest_every == 0:
            rest = rest_of(ref.position, rest_rot)
            rest_rot = rest_rot if rest is None else rest
        tilt[k] = np.degrees(plant.tilt[0])
        angle[k] = np.degrees(np.linalg.norm(log_so3(rot @ rest_rot.T)))
        slack[k] = (plant.cable_tensions[0] < SLACK_N) & (k > 0)  # none before the first command
        steered = getattr(controller, "reference_rotation", None)
        if k > 0 and steered is not None:
            steer[k] = np.degrees(np.linalg.norm(log_so3(rot @ steered.T)))
        if k == n:
            break
        state = State(plant.position[0].copy(), plant.velocity[0].copy(),
                      plant.orientation[0].copy(), plant.angular_velocity[0].copy())
        cmd = controller.compute(state, Setpoint(ref.position, ref.velocity, ref.acceleration),
                                 dt)
        plant.step(np.asarray(cmd, dtype=np.float64)[None], dt)
    return BoxRun(times, pos, refs, tilt, angle, steer, slack, trajectory.duration)


def start_orientation(plant: object, robot: RobotDescription,
                      position: np.ndarray) -> np.ndarray | None:
    """Where a run on ``plant`` starts the end effector's orientation (w x y z): a box held
    still at ``position`` hangs at its static rest there; None (upright) for a point end
    effector, a point-mass plant or where there is no rest."""
    if not isinstance(plant, MujocoPlant) or robot.mechanics.end_effector.is_point:
        return None
    rest = static_rest(robot)(np.asarray(position, dtype=np.float64).reshape(3), np.eye(3))
    return None if rest is None else quat_of(rest)
