"""TickTrigger: one computation per tick when states and ticks run at the same rate, whatever
their phase and jitter; the first state after a tick otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.tick_trigger import TickTrigger, fresh_window

PERIOD = 0.002  # 500 Hz, both clocks


def computations(trigger: TickTrigger, phase: float, jitter: float, n: int = 5000,
                 seed: int = 0) -> int:
    """Ticks at k * PERIOD, states at k * PERIOD + phase + jitter (uniform, one-sided late)."""
    rng = np.random.default_rng(seed)
    events = [(k * PERIOD, "tick") for k in range(n)]
    events += [(k * PERIOD + phase + rng.uniform(0, jitter), "state") for k in range(n)]
    done = 0
    for t, kind in sorted(events):
        done += trigger.tick(t) if kind == "tick" else trigger.state(t)
    return done


@pytest.mark.parametrize("phase", [-0.0001, 0.0, 0.0001, 0.001, 0.0019])
def test_one_computation_per_tick_at_any_phase(phase):
    done = computations(TickTrigger(fresh_window(PERIOD)), phase, jitter=0.0003)
    assert done >= 5000 - 2, done


def test_waiting_only_for_the_first_state_after_the_tick_loses_periods_near_phase_zero():
    """fresh = 0 is the rule before: near phase 0 it loses periods (the soak's 0.6 %)."""
    done = computations(TickTrigger(0.0), -0.0001, jitter=0.0003)
    assert done < 5000 * 0.9, done


def test_an_old_unused_state_waits_for_the_next_one():
    trigger = TickTrigger(0.001)
    assert not trigger.state(0.0)
    assert not trigger.tick(0.0015)  # 1.5 ms old: wait for a fresh one
    assert trigger.state(0.002)  # the first state after the tick
    assert not trigger.state(0.0025)
    assert trigger.tick(0.003)  # 0.5 ms old and unused: at once
    assert not trigger.tick(0.005)  # nothing unused: armed
    assert trigger.state(0.0052)


def test_fresh_window_is_half_a_period_at_most_1_ms():
    assert fresh_window(0.1) == 0.001 and fresh_window(0.001) == 0.0005
    with pytest.raises(ValueError, match="fresh must be >= 0 s"):
        TickTrigger(-1.0)
