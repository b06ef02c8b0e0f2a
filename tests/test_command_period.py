"""The learned command period (cdpr_ros.safety.command_period) and the watchdog timeout rule
it feeds (robot_boundary.command_timeout): steady rates, one late command, jitter, rate
changes, bounds, and what trips a Watchdog run on the learned timeout."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.safety.command_period import (
    AUTO_TIMEOUT_PERIODS,
    AUTO_TIMEOUT_S,
    MIN_GAPS,
    MIN_TIMEOUT_S,
    CommandPeriod,
)
from cdpr_ros.safety.watchdog import Watchdog


def feed(learner: CommandPeriod, gaps, start: float = 100.0) -> float:
    """Commands stamped ``gaps`` apart; the last one's stamp."""
    t = start
    learner.observe(t)
    for gap in gaps:
        t += gap
        learner.observe(t)
    return t


def test_the_fallback_until_enough_gaps_then_the_period():
    learner = CommandPeriod()
    assert learner.period is None and learner.timeout == AUTO_TIMEOUT_S
    t = feed(learner, [0.1] * (MIN_GAPS - 1))
    assert learner.period is None and learner.timeout == AUTO_TIMEOUT_S
    learner.observe(t + 0.1)
    assert learner.period == pytest.approx(0.1)
    assert learner.timeout == pytest.approx(AUTO_TIMEOUT_PERIODS * 0.1)


@pytest.mark.parametrize("rate", [10.0, 20.0, 50.0, 100.0])
def test_steady_rates(rate):
    learner = CommandPeriod()
    feed(learner, [1 / rate] * 40)
    assert learner.period == pytest.approx(1 / rate)
    assert learner.timeout == pytest.approx(max(MIN_TIMEOUT_S, 2.5 / rate))


def test_one_late_command_moves_nothing():
    learner = CommandPeriod()
    t = feed(learner, [0.1] * 20)
    # one computed 0.2 s late (from a later state), the next in its slot: gaps 0.3 and 0.0
    for gap in (0.3, 0.0, 0.1, 0.1):
        t += gap
        learner.observe(t)
        assert learner.period == pytest.approx(0.1), gap


def test_jitter():
    rng = np.random.default_rng(3)
    learner = CommandPeriod()
    t = feed(learner, [0.01] * 16)
    periods = []
    for _ in range(5000):  # 100 Hz, each command up to 4 ms late against its slot
        slot = t + 0.01
        learner.observe(slot + rng.uniform(0.0, 0.004))
        t = slot
        assert learner.period is not None
        periods.append(learner.period)
    # gaps of 6..14 ms: the period stays near 10 ms
    assert 0.0085 <= min(periods) and max(periods) <= 0.0125
    assert np.mean(periods) == pytest.approx(0.01, rel=0.01)


def test_a_rate_decrease_is_learned_within_three_gaps():
    learner = CommandPeriod()
    t = feed(learner, [0.05] * 30)
    for _ in range(3):  # 20 Hz -> 10 Hz: each gap is inside the old 0.125 s timeout
        assert learner.timeout > 0.1
        t += 0.1
        learner.observe(t)
    assert learner.period == pytest.approx(0.1)
    assert learner.timeout == pytest.approx(0.25)


def test_a_rate_increase_shortens_the_timeout_only_once_it_is_the_majority():
    learner = CommandPeriod()
    t = feed(learner, [0.1] * 30)
    timeouts = []
    for _ in range(20):  # 10 Hz -> 100 Hz
        t += 0.01
        learner.observe(t)
        timeouts.append(learner.timeout)
    assert timeouts[:7] == pytest.approx([0.25] * 7)  # the long window still says 0.1 s
    assert timeouts[-1] == MIN_TIMEOUT_S  # 2.5 x 10 ms is under the floor
    assert all(np.diff(timeouts) <= 0)  # never up on the way


def test_bounds_and_outages():
    fast = CommandPeriod()
    feed(fast, [0.001] * 30)  # 1 kHz: the floor, not 2.5 ms
    assert fast.period == pytest.approx(0.001) and fast.timeout == MIN_TIMEOUT_S
    slow = CommandPeriod()
    feed(slow, [0.3] * 30)  # 3.3 Hz: never more than the fallback
    assert slow.period == pytest.approx(0.3) and slow.timeout == AUTO_TIMEOUT_S
    learner = CommandPeriod()
    t = feed(learner, [0.1] * 10)
    for _ in range(10):  # outages (a restarted controller) are not periods
        t += 2.0
        learner.observe(t)
    assert learner.period == pytest.approx(0.1)
    t = feed(learner, [0.6] * 10, start=t)
    assert learner.period == pytest.approx(0.1)
    learner.observe(t - 1.0)  # a clock step back: ignored
    assert learner.period == pytest.approx(0.1)


def test_forget_goes_back_to_the_fallback_and_relearns_from_new_gaps_only():
    learner = CommandPeriod()
    t = feed(learner, [0.01] * 30)
    learner.forget()
    assert learner.period is None and learner.timeout == AUTO_TIMEOUT_S
    # the first command after forget starts over: the 0.1 s since the last is not a gap yet
    feed(learner, [0.1] * (MIN_GAPS - 1), start=t + 0.1)
    assert learner.period is None
    learner.observe(t + 0.1 + 0.1 * MIN_GAPS)
    assert learner.period == pytest.approx(0.1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(min_gaps=0), "min_gaps"), (dict(window=4, min_gaps=5), "min_gaps"),
    (dict(rise_gaps=0), "rise_gaps"), (dict(min_gaps=2, rise_gaps=3), "rise_gaps"),
    (dict(periods=0.0), "periods"), (dict(periods=float("nan")), "periods"),
    (dict(low=0.0), "low"), (dict(low=0.6, high=0.5), "low"),
    (dict(high=float("inf")), "high")])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CommandPeriod(**kwargs)


def run(arrivals: list[float], until: float, forget_at: float | None = None,
        tick: float = 0.01) -> tuple[Watchdog, list[float]]:
    """A Watchdog on the learned timeout, as the robot boundary runs it: commands stamped as
    they arrive, the learner fed with each, checked every ``tick`` s; the learner forgets at
    ``forget_at`` (a rate parameter changed). Returns the watchdog and the times it tripped."""
    learner = CommandPeriod()
    dog = Watchdog(learner.timeout)
    trips: list[float] = []
    pending = sorted(arrivals)
    now = pending[0]
    while now <= until:
        if forget_at is not None and now >= forget_at:
            learner.forget()
            dog.timeout = learner.timeout
            forget_at = None
        while pending and pending[0] <= now:
            arrival = pending.pop(0)
            dog.on_valid(arrival)
            learner.observe(arrival)
            dog.timeout = learner.timeout
        if dog.check(now):
            trips.append(now)
        now += tick
    return dog, trips


@pytest.mark.parametrize("period, within", [(0.1, 0.3), (0.01, 0.035)])
def test_a_dead_controller_is_held_within_three_periods(period, within):
    last = 1.0 + 50 * period
    _, trips = run(list(np.arange(1.0, last + 1e-9, period)), last + 1.0, tick=0.001)
    assert len(trips) == 1 and 0 < trips[0] - last <= within


def test_a_rate_change_trips_unless_announced():
    """100 Hz -> 10 Hz: the first 0.1 s gap is four old timeouts; announced (forget as the
    rate parameter changes), the fallback covers it until 10 Hz is learned."""
    fast = list(np.arange(1.0, 2.0, 0.01))
    change = fast[-1] + 0.003
    slow = list(np.arange(change + 0.1, 4.0, 0.1))
    _, trips = run(fast + slow, 4.0)
    assert trips and trips[0] - fast[-1] <= MIN_TIMEOUT_S + 0.01
    dog, trips = run(fast + slow, 4.0, forget_at=change)
    assert trips == [] and dog.timeout == pytest.approx(0.25)
    # and back up to 100 Hz: no announcement needed
    back = list(np.arange(slow[-1] + 0.01, 5.0, 0.01))
    dog, trips = run(fast + slow + back, 5.0, forget_at=change)
    assert trips == [] and dog.timeout == MIN_TIMEOUT_S


def test_which_timeout_wins():
    """An explicit command_timeout, then expected_command_period, then the learned period,
    then the fallback; lockstep or watchdog false: off."""
    from cdpr_ros.ros.robot_boundary import PARAMETERS, command_timeout

    values = PARAMETERS.defaults()
    learned = CommandPeriod()
    assert command_timeout(values, learned=learned) == (AUTO_TIMEOUT_S, "fallback")
    feed(learned, [0.05] * 10)
    assert command_timeout(values, learned=learned) == (pytest.approx(0.125), "learned")
    assert command_timeout(dict(values, expected_command_period=0.1), learned=learned) == \
        (pytest.approx(0.25), "expected_command_period")
    assert command_timeout(dict(values, command_timeout=2.0, expected_command_period=0.1),
                           learned=learned) == (2.0, "command_timeout")
    assert command_timeout(values, lockstep=True, learned=learned) == (0.0, "off")
    assert command_timeout(dict(values, watchdog=False), learned=learned) == (0.0, "off")
