"""The simulator's command checks and its two stepping modes, without DDS; sim_node's table."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.robot import load_robot
from cdpr_ros.simulation.steppers import (
    REPEAT_FIRST_STATE_S,
    Counts,
    LockstepStepper,
    RealTimeStepper,
    Tick,
)

ROBOT = load_robot()
START = np.array([0.5, 0.0, 1.0])
HOLD = np.array([5.0, 5.0, 5.0, 5.0])
MS = 10**6


def plant() -> Plant:
    p = Plant(ROBOT, 1, "fine", 1e-3)
    p.reset(START[None])
    return p


def reference(*segments: tuple[np.ndarray, float]) -> np.ndarray:
    """The position after holding each (tensions, seconds) in turn, from START at rest."""
    p = plant()
    for tensions, dt in segments:
        p.step(np.asarray(tensions, dtype=np.float64)[None], dt)
    return p.position[0]


# ------------------------------------------------------------------------- command checks

@pytest.mark.parametrize("bad", [[float("nan"), 1.0, 1.0, 1.0], [1.0, float("inf"), 1.0, 1.0],
                                 [1.0, 2.0, 3.0], [1.0] * 5, []])
def test_wrong_length_or_non_finite_is_rejected_and_counted(bad):
    stepper = RealTimeStepper(plant(), 0)
    checked = stepper.check(bad)
    assert checked.tensions is None and not checked.clipped
    assert stepper.counts == Counts(commands=0, rejected=1, clipped=0, gaps=0)


def test_out_of_range_tensions_are_clipped_and_counted():
    stepper = LockstepStepper(plant(), 100 * MS, 1.0, 0.0)
    checked = stepper.check([20.0, -3.0, 5.0, 5.0])
    np.testing.assert_array_equal(checked.tensions, [15.0, 0.0, 5.0, 5.0])
    assert checked.clipped
    ok = stepper.check(HOLD)
    np.testing.assert_array_equal(ok.tensions, HOLD)
    assert not ok.clipped
    assert asdict(stepper.counts) == {"commands": 2, "rejected": 0, "clipped": 1, "gaps": 0,
                                      "tilt_holds": 0}


# ------------------------------------------------------------------------------ real time

def test_real_time_is_braked_until_the_first_command_then_holds_each_from_its_arrival():
    stepper = RealTimeStepper(plant(), 0, hold_until_first_command=True)
    stepper.integrate_to(500 * MS)
    np.testing.assert_array_equal(stepper.plant.position[0], START)  # braked
    other = np.array([6.0, 4.0, 5.0, 5.0])
    stepper.on_command(HOLD, 500 * MS, 0.5)
    stepper.integrate_to(600 * MS)
    stepper.on_command(other, 650 * MS, 0.65)  # integrates to its arrival with HOLD first
    stepper.integrate_to(700 * MS)
    want = reference((HOLD, 0.1), (HOLD, 0.05), (other, 0.05))
    np.testing.assert_allclose(stepper.plant.position[0], want, rtol=0, atol=1e-15)


def test_real_time_without_brakes_holds_zero_tensions_from_the_start():
    stepper = RealTimeStepper(plant(), 0, hold_until_first_command=False)
    stepper.integrate_to(200 * MS)
    stepper.integrate_to(100 * MS)  # the past: nothing
    want = reference((np.zeros(4), 0.2))
    np.testing.assert_allclose(stepper.plant.position[0], want, rtol=0, atol=1e-15)
    assert stepper.plant.position[0][2] < START[2]  # falling


def test_real_time_counts_a_gap_for_commands_over_one_and_a_half_periods_apart():
    stepper = RealTimeStepper(plant(), 0, expected_command_period=0.1)
    arrivals = [10.0, 10.1, 10.24, 10.38, 10.54, 10.68]  # 10.54 is 0.16 s after 10.38
    gaps = [stepper.on_command(HOLD, int(t * 1e9), t) for t in arrivals]
    assert gaps == [False, False, False, False, True, False]
    assert stepper.counts.gaps == 1
    stepper.expected_command_period = 0.0  # off
    assert not stepper.on_command(HOLD, int(20e9), 20.0)
    assert stepper.counts.gaps == 1


def test_real_time_reset_brakes_again_and_drops_the_command():
    stepper = RealTimeStepper(plant(), 0, hold_until_first_command=True)
    stepper.on_command(HOLD, 0, 0.0)
    stepper.integrate_to(300 * MS)
    assert not np.allclose(stepper.plant.position[0], START)
    stepper.reset(START)
    assert stepper.braked
    np.testing.assert_array_equal(stepper.command, np.zeros(4))
    stepper.integrate_to(600 * MS)
    np.testing.assert_array_equal(stepper.plant.position[0], START)


# ------------------------------------------------------------------------------- lockstep

def test_lockstep_advances_one_step_on_the_command_for_the_current_stamp_only():
    stepper = LockstepStepper(plant(), 100 * MS, 1.0, 0.0)
    assert not stepper.on_command(HOLD, 100 * MS, 0.01)  # not for now: ignored
    assert stepper.sim_ns == 0 and not stepper.started
    assert stepper.on_command(HOLD, 0, 0.02)
    assert stepper.sim_ns == 100 * MS and stepper.started
    assert not stepper.on_command(HOLD, 0, 0.03)  # that stamp is done
    stepper.step_ns = 50 * MS  # control_period changed
    assert stepper.on_command(HOLD, 100 * MS, 0.04)
    assert stepper.sim_ns == 150 * MS
    want = reference((HOLD, 0.1), (HOLD, 0.05))
    np.testing.assert_allclose(stepper.plant.position[0], want, rtol=0, atol=1e-15)
    assert stepper.counts.gaps == 0


def test_lockstep_repeats_the_first_state_until_someone_answers():
    stepper = LockstepStepper(plant(), 100 * MS, 0.2, 0.0)
    ticks = [stepper.tick(t) for t in (0.1, 0.4, 0.51, 0.9, 1.02, 5.0)]
    assert ticks == [Tick.NOTHING, Tick.NOTHING, Tick.REPEAT, Tick.NOTHING, Tick.REPEAT,
                     Tick.REPEAT]
    assert REPEAT_FIRST_STATE_S == 0.5
    assert stepper.sim_ns == 0 and stepper.counts.gaps == 0  # never times out before a start
    np.testing.assert_array_equal(stepper.plant.position[0], START)


def test_lockstep_steps_with_the_held_command_after_the_timeout_and_counts_a_gap():
    stepper = LockstepStepper(plant(), 100 * MS, 0.2, 0.0)
    stepper.on_command(HOLD, 0, 1.0)
    assert stepper.tick(1.1) is Tick.NOTHING
    assert stepper.tick(1.21) is Tick.TIMEOUT
    assert stepper.sim_ns == 200 * MS and stepper.counts.gaps == 1
    assert stepper.tick(1.3) is Tick.NOTHING  # the wait starts again at the step
    stepper.timeout = 1.0
    assert stepper.tick(1.5) is Tick.NOTHING
    assert stepper.on_command(np.zeros(4), 200 * MS, 1.6)
    want = reference((HOLD, 0.1), (HOLD, 0.1), (np.zeros(4), 0.1))
    np.testing.assert_allclose(stepper.plant.position[0], want, rtol=0, atol=1e-15)


def test_lockstep_reset_keeps_the_time_and_drops_the_command():
    stepper = LockstepStepper(plant(), 100 * MS, 0.2, 0.0)
    stepper.on_command(HOLD, 0, 0.0)
    stepper.reset(START)
    assert stepper.sim_ns == 100 * MS
    np.testing.assert_array_equal(stepper.command, np.zeros(4))
    assert stepper.tick(0.3) is Tick.TIMEOUT  # held command is now zero
    np.testing.assert_allclose(stepper.plant.position[0], reference((np.zeros(4), 0.1)),
                               rtol=0, atol=1e-15)


# ------------------------------------------------------------------------ the node's table

def test_sim_node_table_has_units_and_the_integration_modes_as_choices():
    from cdpr_ros.model.dynamics import INTEGRATION_MODES
    from sim_node.sim_node import PARAMETERS

    assert PARAMETERS["integration_mode"].choices == INTEGRATION_MODES
    assert PARAMETERS["integration_mode"].check("bogus")
    for name in ("physics_rate", "state_rate", "marker_rate", "control_period",
                 "lockstep_timeout", "expected_command_period", "initial_position"):
        assert PARAMETERS[name].unit, name
