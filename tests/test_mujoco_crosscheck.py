"""The project's own physics against an independent engine: with a point end effector, no
pulleys, rigid cables and massless drums, MuJoCo (RK4 at 1 ms) and the fine plant (velocity
Verlet at 1 ms) given the same tension sequence follow the same path.

The two differ by their integrators' errors only. Velocity Verlet's global position error over
a time T is O(h^2) (here the difference the fine plant makes against itself at h / 4 bounds
it: measured below), RK4's is O(h^4), far below; the bound asserted is the issue's 0.1 mm,
and the test also states the integrator difference it measured."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.kinematics import sample_feasible, static_tensions
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.trajectories import make_timed

DT = 0.1
DURATION_S = 10.0
BOUND_M = 1e-4


def pid_circle_tensions() -> tuple[np.ndarray, np.ndarray]:
    """The tensions the tuned PID sends at 10 Hz while it tracks the circle on the fine plant,
    and the start."""
    robot = load_robot()
    pid = make_controller("pid", robot, DT)
    plant = Plant(robot, 1, "fine")
    traj = make_timed("circle")
    start = traj.sample(0.0)
    plant.reset(start.position[None])
    tensions = []
    for k in range(int(DURATION_S / DT)):
        ref = traj.sample(k * DT)
        cmd = pid.compute(State(plant.position[0], plant.velocity[0]),
                          Setpoint(ref.position, ref.velocity, ref.acceleration), DT)
        plant.step(np.asarray(cmd)[None], DT)
        tensions.append(plant.applied[0].copy())
    return start.position, np.array(tensions)


def random_feasible_tensions(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Static tensions at a random feasible point, with a random +-0.5 N on each cable each
    period: a wandering path that stays inside the frame for 10 s."""
    robot = load_robot()
    rng = np.random.default_rng(seed)
    start = sample_feasible(robot, rng, 1)[0]
    base = static_tensions(robot, start[None])[0]
    steps = int(DURATION_S / DT)
    return start, np.clip(base + rng.uniform(-0.5, 0.5, (steps, 4)), 0.0, 15.0)


def replay(plant, start: np.ndarray, tensions: np.ndarray) -> np.ndarray:
    plant.reset(start[None])
    path = [plant.position[0].copy()]
    for t in tensions:
        plant.step(t[None], DT)
        path.append(plant.position[0].copy())
    return np.array(path)


@pytest.mark.parametrize("sequence", [pid_circle_tensions, random_feasible_tensions])
def test_mujoco_and_the_fine_plant_agree_on_a_point_mass(sequence):
    robot = load_robot()
    start, tensions = sequence()
    fine = replay(Plant(robot, 1, "fine"), start, tensions)
    mujoco_path = replay(MujocoPlant(robot, 1), start, tensions)
    fine_quarter = replay(Plant(robot, 1, "fine", physics_dt=2.5e-4), start, tensions)
    moved = np.max(np.linalg.norm(fine - start, axis=1))
    difference = np.max(np.linalg.norm(mujoco_path - fine, axis=1))
    verlet_error = np.max(np.linalg.norm(fine_quarter - fine, axis=1))
    print(f"{sequence.__name__}: moved {moved:.3f} m, MuJoCo - fine {difference * 1e3:.4f} mm, "
          f"fine at h/4 - fine {verlet_error * 1e3:.4f} mm")
    assert moved > 0.1  # the path goes somewhere
    assert difference < BOUND_M
    # what is left is the fine plant's own O(h^2) error: MuJoCo's RK4 is nearer h/4's path
    assert np.max(np.linalg.norm(mujoco_path - fine_quarter, axis=1)) < difference


def test_a_box_tied_at_its_centre_is_the_point_mass():
    """Mass and inertia of a box change nothing while every cable is tied at its centre."""
    data = load_robot().to_dict()
    data["end_effector"] = {"size": [0.1, 0.1, 0.1]}
    start, tensions = pid_circle_tensions()
    point = replay(MujocoPlant(load_robot(), 1), start, tensions)
    box = replay(MujocoPlant(RobotDescription.from_dict(data), 1), start, tensions)
    assert np.max(np.abs(box - point)) < 1e-9
