"""The one waypoint rule (index from 1, advance on arrival or budget, hold the last) and the
offline protocol that runs it, unchanged to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.base import Setpoint, State
from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import PIDController
from cdpr_ros.evaluation.protocols import _at_limit, run_waypoints
from cdpr_ros.model.robot import load_robot
from cdpr_ros.reference.trajectories import make_timed, waypoints
from cdpr_ros.reference.waypoints import WaypointSequencer, waypoint_list, within_tolerance
from cdpr_ros.rl.task import CDPRTask, TaskConfig

ROBOT = load_robot()
PTS = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.0, 1.0]])


def test_within_tolerance_on_every_axis_batched():
    target = np.array([0.0, 0.0, 1.0])
    assert within_tolerance(np.array([0.01, -0.01, 1.009]), target, 0.01)
    assert not within_tolerance(np.array([0.0, 0.0, 1.0101]), target, 0.01)
    batch = np.array([[0.005, 0.0, 1.0], [0.0, 0.02, 1.0]])
    assert within_tolerance(batch, target, 0.01).tolist() == [True, False]


def test_starts_at_waypoint_1_and_the_first_update_starts_the_clock():
    seq = WaypointSequencer(PTS, tolerance=0.01, budget=10)
    assert (seq.index, seq.final, seq.finished) == (1, False, False)
    np.testing.assert_array_equal(seq.target, PTS[1])
    assert not seq.update(100, position=PTS[1])  # starts the clock only, even if there
    assert seq.since == 100 and seq.index == 1
    assert seq.update(101, position=PTS[1]) and seq.index == 2 and seq.final


def test_advances_on_arrival_on_every_axis_or_after_the_budget_and_holds_the_last():
    seq = WaypointSequencer(PTS, tolerance=0.01, budget=10)
    seq.restart(now=0)
    near_but_not_on_z = PTS[1] + [0.0, 0.0, 0.011]
    assert not seq.update(9, position=near_but_not_on_z)
    assert seq.update(10, position=near_but_not_on_z)  # budget spent
    assert seq.index == 2 and seq.since == 10
    assert not seq.update(15, position=PTS[0])
    assert seq.update(16, position=PTS[2] + 0.009)  # arrived at the last: finished
    assert (seq.index, seq.final, seq.finished) == (2, True, True)
    assert not seq.update(100, position=PTS[0]) and seq.index == 2  # held
    seq.restart()
    assert (seq.index, seq.since, seq.finished) == (1, None, False)


def test_tolerance_and_budget_can_change_between_updates():
    seq = WaypointSequencer(PTS, tolerance=0.01, budget=10)
    seq.restart(now=0)
    off = PTS[1] + 0.03
    assert not seq.update(1, position=off)
    seq.tolerance = 0.05
    assert seq.update(2, position=off)
    seq.budget = 1
    assert seq.update(3, position=PTS[0])


def test_arrived_given_by_the_caller():
    seq = WaypointSequencer(PTS, tolerance=0.01, budget=10)
    seq.restart(now=0)
    assert seq.update(1, arrived=True) and seq.index == 2
    with pytest.raises(ValueError, match="position or arrived"):
        seq.update(2)


def test_one_waypoint_is_finished_from_the_start_and_bad_shapes_are_refused():
    seq = WaypointSequencer(PTS[:1], tolerance=0.01, budget=10)
    assert (seq.index, seq.final, seq.finished) == (0, True, True)
    seq.restart(now=0)
    assert not seq.update(50, position=PTS[1])
    for bad in (np.zeros((0, 3)), np.zeros((2, 2)), np.zeros(3)):
        with pytest.raises(ValueError, match="waypoints"):
            WaypointSequencer(bad, 0.01, 1)


def test_waypoint_list_of_shapes_and_of_point_to_point():
    np.testing.assert_array_equal(waypoint_list("circle", make_timed("circle")),
                                  waypoints("circle"))
    np.testing.assert_array_equal(
        waypoint_list("spiral2", make_timed("spiral2"), 30, (0.1, 0.0, 1.2), 0.3),
        waypoints("spiral2", 30, (0.1, 0.0, 1.2), 0.3))
    start, goal = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.3, 1.2])
    pts = waypoint_list("point", make_timed("point", start=start, goal=goal))
    np.testing.assert_array_equal(pts, [start, goal])


# ----------------------------------------------------------------- the protocol, to the bit
def run_waypoints_as_before(controller, robot, points, config):
    """``run_waypoints`` as it was before the sequencer (commit 1f5b559), the oracle."""
    points = np.asarray(points, dtype=np.float64)
    task = CDPRTask(robot, config, n=1, seed=0)
    task.set_state(points[0][None], np.zeros((1, 3)), target=points[min(1, len(points) - 1)][None])
    controller.reset()
    errors, times = [0.0], [0.0]
    positions = [task.plant.position[0].copy()]
    steps = reached = saturated = 0
    for k in range(1, len(points)):
        target = points[k]
        task.set_target(target[None])
        setpoint = Setpoint(target)
        for _ in range(config.max_steps):
            p, v = task.plant.observe()
            tensions = controller.compute(State(p[0], v[0]), setpoint, config.dt)
            _, _, terminated, _, hit, _ = task.step_tensions(np.asarray(tensions)[None])
            steps += 1
            saturated += _at_limit(robot, task.plant.applied[0])
            positions.append(task.plant.position[0].copy())
            if terminated[0]:
                reached += int(hit[0])
                break
        errors.append(float(np.linalg.norm(task.plant.position[0] - target)))
        times.append(steps * config.dt)
    return np.array(errors), np.array(times), np.array(positions), reached, steps, saturated


OUT_OF_BOUNDS = np.array([[0.5, 0.0, 1.0], [0.9, 0.0, 0.2], [1.5, 0.0, 0.1], [0.5, 0.0, 1.0]])


@pytest.mark.parametrize("points, dt, mode", [
    (waypoints("circle"), 0.1, "fine"),     # every waypoint reached
    (waypoints("circle"), 0.05, "fine"),    # some waypoints end on the budget
    (waypoints("circle"), 0.1, "paper"),
    (OUT_OF_BOUNDS, 0.1, "fine"),           # a target outside the bounds ends on leaving them
    (waypoints("circle")[:1], 0.1, "fine"),  # nothing to do
])
def test_run_waypoints_unchanged_to_the_bit(points, dt, mode):
    config = TaskConfig(dt=dt, mode=mode)
    gains = load_gains(None, dt)
    got = run_waypoints(PIDController(ROBOT, gains), ROBOT, points, config)
    errors, times, positions, reached, steps, saturated = run_waypoints_as_before(
        PIDController(ROBOT, gains), ROBOT, points, config)
    for new, old in ((got.errors, errors), (got.times, times), (got.positions, positions)):
        assert new.shape == old.shape and new.tobytes() == old.tobytes()
    assert (got.reached, got.steps, got.saturated_steps) == (reached, steps, saturated)
    if dt == 0.05:
        assert got.reached < len(points) - 1  # the budget case is exercised
