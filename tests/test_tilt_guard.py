"""The tilt guard (cdpr_ros.safety.tilt) and its wiring into the simulator's steppers: on the
box end effector tied at its four top corners the tuned PID turns the box over (tilt past
90 deg) on the circle and on spiral 2; with ``tilt_limit`` 30 deg the drums brake before that,
the tilt never exceeds the limit by more than the derived bound, and the hold is counted once
and stays until a reset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.evaluation.runs import make_controller
from cdpr_ros.model.dynamics import Plant, sub_steps
from cdpr_ros.model.mujoco_plant import MujocoPlant, tilt_of
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.trajectories import make_timed
from cdpr_ros.safety.tilt import (
    TiltGuard,
    angular_acceleration_bound,
    overshoot_bound,
    tilt_speed,
)
from cdpr_ros.simulation.steppers import LockstepStepper, RealTimeStepper

CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05], [-0.05, 0.05, 0.05]]
BOX = {"size": [0.1, 0.1, 0.1], "attachments": CORNERS}
FULL = {"pulleys": True, "drum_inertia": 1e-4, "cable_stiffness": 2e4, "cable_damping": 5.0}
DT = 0.1  # control period, s (10 Hz)
STEP_NS = 100_000_000
LIMITS = [30.0, 45.0]  # deg: the first swing (0.1 s in) reaches 29 deg, 45 deg seconds later


def robot_with(**sections) -> RobotDescription:
    data = load_robot().to_dict()
    data.update(sections)
    return RobotDescription.from_dict(data)


class Recorded(MujocoPlant):
    """A MuJoCo plant that takes every step one MuJoCo step at a time (bit for bit the same
    steps where the plant sets nothing between them) and records the tilt and the largest
    real cable tension after each: what happens inside a stepper's step, whatever it slices."""

    def __init__(self, robot: RobotDescription) -> None:
        super().__init__(robot, 1, 1e-3)
        self.tilts: list[float] = []
        self.peak_tension = 0.0

    def step(self, tensions: np.ndarray, dt: float) -> None:
        n = sub_steps(dt, self.physics_dt)
        for _ in range(n):
            super().step(tensions, dt / n)
            self.tilts.append(float(self.tilt[0]))
            self.peak_tension = max(self.peak_tension, float(self.cable_tensions.max()))


def pid_command(ctrl, plant, trajectory, t: float) -> np.ndarray:
    ref = trajectory.sample(t)
    return np.asarray(ctrl.compute(State(plant.position[0].copy(), plant.velocity[0].copy()),
                                   Setpoint(ref.position, ref.velocity, ref.acceleration), DT))


def run_lockstep(plant, robot: RobotDescription, traj: str, limit: float, seconds: float,
                 stop_above: float | None = None) -> tuple[LockstepStepper, list[float]]:
    """The tuned PID at 10 Hz through a LockstepStepper; the tilt after each step."""
    trajectory = make_timed(traj)
    plant.reset(trajectory.sample(0.0).position[None])
    ctrl = make_controller("pid", robot, DT)
    ctrl.reset()
    stepper = LockstepStepper(plant, STEP_NS, 1.0, 0.0)
    stepper.tilt_limit = limit
    tilts = []
    for k in range(int(round(seconds / DT))):
        checked = stepper.check(pid_command(ctrl, plant, trajectory, k * DT))
        assert checked.tensions is not None
        assert stepper.on_command(checked.tensions, stepper.sim_ns, 0.0)
        tilts.append(float(plant.tilt[0]))
        if stop_above is not None and tilts[-1] > stop_above:
            break
    return stepper, tilts


def run_realtime(plant, robot: RobotDescription, traj: str, limit: float, seconds: float,
                 stop_above: float | None = None) -> tuple[RealTimeStepper, list[float]]:
    """The tuned PID at 10 Hz through a RealTimeStepper with state ticks every 7 ms between
    the commands (as sim_node's state timer); the tilt after each tick."""
    trajectory = make_timed(traj)
    plant.reset(trajectory.sample(0.0).position[None])
    ctrl = make_controller("pid", robot, DT)
    ctrl.reset()
    stepper = RealTimeStepper(plant, 0)
    stepper.tilt_limit = limit
    tilts = []
    for k in range(int(round(seconds / DT))):
        now = k * STEP_NS
        stepper.integrate_to(now)
        checked = stepper.check(pid_command(ctrl, plant, trajectory, k * DT))
        assert checked.tensions is not None
        stepper.on_command(checked.tensions, now, k * DT)
        for tick in range(7_000_000, STEP_NS, 7_000_000):
            stepper.integrate_to(now + tick)
            tilts.append(float(plant.tilt[0]))
        if stop_above is not None and max(tilts[-14:]) > stop_above:
            break
    return stepper, tilts


# ------------------------------------------------------------------------ the pure guard
def test_the_guard_trips_on_the_predicted_tilt_latches_and_clears():
    guard = TiltGuard(0.5)
    assert not guard.check(0.4, 20.0, 0.004)  # 0.48 predicted: below the limit
    assert not guard.tripped and guard.trips == 0 and guard.reason == ""
    assert guard.check(0.4, 30.0, 0.004)  # 0.52 predicted: holds before the limit
    assert guard.tripped and guard.trips == 1 and guard.tilt_at_trip == 0.4
    assert "tilt 22.9 deg" in guard.reason and "tilt_limit 28.6 deg" in guard.reason
    assert "\n" not in guard.reason
    assert guard.check(0.0, 0.0, 0.004) and guard.trips == 1  # latched, counted once
    assert guard.clear() and not guard.tripped and guard.reason == ""
    assert not guard.clear()
    assert not guard.check(0.0, 0.0, 0.004)


def test_the_horizon_is_the_longer_of_its_own_and_the_check_interval():
    assert not TiltGuard(0.5).check(0.3, 3.0, 0.004)
    assert TiltGuard(0.5, horizon=0.1).check(0.3, 3.0, 0.004)
    assert TiltGuard(0.5, horizon=0.001).check(0.3, 3.0, 0.1)


def test_off_never_trips_and_a_non_finite_tilt_trips():
    assert not TiltGuard(0.0).check(3.0, 100.0, 1.0)
    for tilt, speed in ((math.nan, 0.0), (0.1, math.inf)):
        guard = TiltGuard(0.5)
        assert guard.check(tilt, speed, 0.004)
        assert guard.reason.startswith("end effector tilt not finite")


@pytest.mark.parametrize(("limit", "horizon", "match"), [
    (-0.1, 0.0, r"tilt limit must be an angle in \[0, pi\] rad \(0 = off\), got -0.1"),
    (4.0, 0.0, r"tilt limit .* got 4.0"),
    (math.nan, 0.0, r"tilt limit .* got nan"),
    (0.5, -1.0, r"tilt horizon must be a finite number >= 0 s, got -1.0"),
])
def test_bad_limits_are_refused(limit, horizon, match):
    with pytest.raises(ValueError, match=match):
        TiltGuard(limit, horizon)


def test_the_stepper_refuses_a_bad_tilt_limit():
    stepper = LockstepStepper(Plant(load_robot(), 1, "paper"), STEP_NS, 1.0, 0.0)
    with pytest.raises(ValueError, match=r"tilt limit .* got -1"):
        stepper.tilt_limit = -1
    with pytest.raises(ValueError, match=r"tilt horizon .* got -0.5"):
        stepper.tilt_horizon = -0.5
    assert stepper.tilt_limit == 0.0


def _rotate(q: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """``q`` (w x y z) turned by ``omega`` (world frame) for ``dt``."""
    angle = np.linalg.norm(omega) * dt
    axis = omega / np.linalg.norm(omega)
    dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    w1, v1, w2, v2 = dq[0], dq[1:], q[0], q[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def test_tilt_speed_is_the_speed_of_the_body_axis_and_bounds_the_tilt_rate():
    upright = np.array([1.0, 0.0, 0.0, 0.0])
    assert tilt_speed(upright, [0.0, 0.0, 5.0]) == 0.0  # a spin about the vertical
    assert tilt_speed(upright, [2.0, 0.0, 0.0]) == pytest.approx(2.0)
    on_side = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # z -> -y
    assert tilt_speed(on_side, [0.0, 0.0, 3.0]) == pytest.approx(3.0)
    rng = np.random.default_rng(0)
    dt, tight = 1e-6, 0
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        omega = rng.normal(size=3) * 10.0
        speed = tilt_speed(q, omega)
        rate = abs(float(tilt_of(_rotate(q, omega, dt)) - tilt_of(q))) / dt
        assert rate <= speed * (1 + 1e-6) + 1e-6
        tight += rate > 0.999 * speed  # the bound is reached when the axis moves in the plane
    assert tight > 0


def test_the_acceleration_bound_holds_in_mujoco():
    robot = robot_with(end_effector=BOX)
    bound = angular_acceleration_bound(robot)
    # four cables of 15 N at sqrt(3) * 5 cm over a 1 kg, 10 cm cube's 1/600 kg m^2
    assert bound == pytest.approx(4 * 15.0 * math.sqrt(3) * 0.05 / (0.02 / 12))
    assert angular_acceleration_bound(load_robot()) == 0.0  # a point: no moment
    plant = MujocoPlant(robot, 1, 1e-3)
    rng = np.random.default_rng(1)
    h = 1e-4
    for _ in range(20):
        q = rng.normal(size=4)
        plant.reset(np.array([[0.0, 0.0, 1.0]]), orientation=q / np.linalg.norm(q))
        plant.step(rng.uniform(0.0, 15.0, (1, 4)), h)
        assert np.linalg.norm(plant.angular_velocity[0]) / h <= bound


# ------------------------------------------------------------------- the steppers, wired
def test_a_guard_that_does_not_trip_leaves_the_path_bit_for_bit():
    """Slices of whole MuJoCo steps: the guarded path is the unguarded one, in lockstep and
    in real time (odd tick lengths)."""
    robot = robot_with(end_effector=BOX)
    for run in (run_lockstep, run_realtime):
        paths = []
        for limit in (0.0, math.pi):
            plant = MujocoPlant(robot, 1, 1e-3)
            stepper, tilts = run(plant, robot, "circle", limit, 2.0)
            assert stepper.counts.tilt_holds == 0
            paths.append((plant.position.copy(), plant.orientation.copy(), tilts))
        assert np.array_equal(paths[0][0], paths[1][0])
        assert np.array_equal(paths[0][1], paths[1][1])
        assert paths[0][2] == paths[1][2]


def test_a_point_mass_has_no_tilt_and_is_never_held():
    robot = load_robot()
    ends = []
    for limit in (0.0, math.radians(1.0)):
        plant = Plant(robot, 1, "paper")
        trajectory = make_timed("circle")
        plant.reset(trajectory.sample(0.0).position[None])
        ctrl = make_controller("pid", robot, DT)
        stepper = LockstepStepper(plant, STEP_NS, 1.0, 0.0)
        stepper.tilt_limit = limit
        for k in range(20):
            stepper.on_command(pid_command(ctrl, plant, trajectory, k * DT), stepper.sim_ns, 0.0)
        assert stepper.counts.tilt_holds == 0 and not stepper.braked
        ends.append(plant.position.copy())
    assert np.array_equal(ends[0], ends[1])


def _assert_held_before_the_turn_over(stepper, plant: Recorded, robot: RobotDescription,
                                      tilts: list[float], limit_deg: float) -> float:
    """Held once, braked since, never above the limit + the derived overshoot bound."""
    assert stepper.counts.tilt_holds == 1 and stepper.tilt_guard.trips == 1
    assert stepper.tilt_guard.tripped and stepper.braked
    assert f"tilt_limit {limit_deg:.1f} deg" in stepper.tilt_guard.reason
    # the bound: checks tilt_check_interval apart, the angular acceleration of the largest
    # real tension the run saw (elastic cables may pull more than tension_max)
    accel = angular_acceleration_bound(robot, max(robot.tension_max, plant.peak_tension))
    margin = overshoot_bound(accel, stepper.tilt_check_interval)
    assert margin < math.radians(2.0)
    assert max(plant.tilts) <= math.radians(limit_deg) + margin
    held_at = stepper.tilt_guard.tilt_at_trip
    assert held_at is not None and plant.tilts[-1] == held_at  # nothing moved after the trip
    assert tilts[-1] == held_at
    return margin


@pytest.mark.parametrize("limit_deg", LIMITS)
def test_the_box_turns_over_on_the_circle_and_the_guard_holds_it_first(limit_deg):
    robot = robot_with(end_effector=BOX)
    free, free_tilts = run_lockstep(MujocoPlant(robot, 1, 1e-3), robot, "circle", 0.0, 14.0,
                                    stop_above=math.pi / 2)
    assert max(free_tilts) > math.pi / 2 and free.counts.tilt_holds == 0

    plant = Recorded(robot)
    stepper, tilts = run_lockstep(plant, robot, "circle", math.radians(limit_deg), 14.0)
    _assert_held_before_the_turn_over(stepper, plant, robot, tilts, limit_deg)
    assert stepper.sim_ns == 140 * STEP_NS  # time went on, braked

    stepper.reset(make_timed("circle").start)  # ~/reset: cleared, free to move again
    assert not stepper.tilt_guard.tripped and not stepper.braked
    assert float(plant.tilt[0]) == 0.0
    stepper.step_ns = 10_000_000
    assert stepper.on_command(np.full(4, 5.0), stepper.sim_ns, 0.0)
    assert float(plant.tilt[0]) > 0.0
    assert not stepper.braked and stepper.counts.tilt_holds == 1


@pytest.mark.parametrize("limit_deg", LIMITS)
def test_the_full_transmission_turns_over_on_spiral2_and_the_guard_holds_it_first(limit_deg):
    robot = robot_with(end_effector=BOX, transmission=FULL)
    free, free_tilts = run_realtime(MujocoPlant(robot, 1, 1e-3), robot, "spiral2", 0.0, 20.0,
                                    stop_above=math.pi / 2)
    assert max(free_tilts) > math.pi / 2 and free.counts.tilt_holds == 0

    plant = Recorded(robot)
    stepper, tilts = run_realtime(plant, robot, "spiral2", math.radians(limit_deg), 20.0)
    _assert_held_before_the_turn_over(stepper, plant, robot, tilts, limit_deg)
    assert stepper.counts.commands == 200  # every command came; none released the brakes
