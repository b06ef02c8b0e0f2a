"""What a controller node aims at: setpoints carried to the state's stamp, held, paired."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.reference.setpoints import (
    CARRY_LIMIT_S,
    SetpointTracker,
    StampedSetpoint,
    StampPairing,
)

S = 1_000_000_000  # ns per s


def sp(stamp_s: float, p=(0.5, 0.0, 1.0), v=(0.1, -0.2, 0.0), a=(0.0, 0.4, -1.0),
       final: bool = False) -> StampedSetpoint:
    return StampedSetpoint(int(round(stamp_s * S)), np.array(p, float), np.array(v, float),
                           np.array(a, float), final)


@pytest.mark.parametrize("lag", [0.05, -0.3, 1.0, -1.0])
def test_carried_by_velocity_and_acceleration_within_a_second(lag):
    ref = sp(2.0)
    out = ref.at(int(round((2.0 + lag) * S)))
    lag_ns = (int(round((2.0 + lag) * S)) - ref.stamp_ns) * 1e-9
    np.testing.assert_array_equal(
        out.position, ref.position + ref.velocity * lag_ns + 0.5 * ref.acceleration * lag_ns**2)
    np.testing.assert_array_equal(out.velocity, ref.velocity + ref.acceleration * lag_ns)
    np.testing.assert_array_equal(out.acceleration, ref.acceleration)


def test_carry_by_hand():
    out = sp(0.0, p=(0, 0, 1), v=(1, 0, 0), a=(0, 2, 0)).at(S // 2)
    np.testing.assert_allclose(out.position, [0.5, 0.25, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.velocity, [1.0, 1.0, 0.0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("stamp_s, final", [(2.0, False), (2.0 + CARRY_LIMIT_S + 1e-6, False),
                                             (0.5, False), (2.3, True)])
def test_used_as_it_is_at_its_stamp_beyond_a_second_or_when_final(stamp_s, final):
    ref = sp(2.0, final=final)
    out = ref.at(int(round(stamp_s * S)))
    for got, want in ((out.position, ref.position), (out.velocity, ref.velocity),
                      (out.acceleration, ref.acceleration)):
        np.testing.assert_array_equal(got, want)


def test_finite():
    assert sp(0.0).finite
    assert not sp(0.0, p=(np.nan, 0, 0)).finite
    assert not sp(0.0, v=(0, np.inf, 0)).finite
    assert not sp(0.0, a=(0, 0, -np.inf)).finite


def test_tracker_holds_where_the_robot_first_was_until_a_setpoint_arrives():
    tracker = SetpointTracker()
    with pytest.raises(RuntimeError, match="no state"):
        tracker.current(0)
    tracker.observe(np.array([0.1, 0.2, 0.3]))
    tracker.observe(np.array([9.0, 9.0, 9.0]))  # later states do not move the hold
    held = tracker.current(5 * S)
    np.testing.assert_array_equal(held.position, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(held.velocity, np.zeros(3))
    np.testing.assert_array_equal(held.acceleration, np.zeros(3))
    tracker.receive(sp(1.0))
    tracker.receive(sp(2.0, p=(0.0, 0.5, 1.0)))  # the newest is used
    out = tracker.current(int(2.1 * S))
    np.testing.assert_array_equal(out.position, sp(2.0, p=(0.0, 0.5, 1.0)).at(int(2.1 * S))
                                  .position)


def test_pairing_by_stamp_either_order_once_each():
    pairing = StampPairing()
    assert pairing.pair(None) is None  # no state yet
    pairing.add(sp(0.1))
    assert pairing.pair(0) is None  # no setpoint of that stamp
    first = pairing.pair(int(0.1 * S))
    assert first is not None and first.stamp_ns == int(0.1 * S)
    assert pairing.pair(int(0.1 * S)) is None  # the same stamp is not paired twice
    # state first (a stamp with no setpoint yet), then its setpoint
    assert pairing.pair(int(0.2 * S)) is None
    pairing.add(sp(0.2))
    assert pairing.pair(int(0.2 * S)).stamp_ns == int(0.2 * S)
    # a setpoint for an older stamp than the last one used is never paired
    pairing.add(sp(0.15))
    assert pairing.pair(int(0.15 * S)) is None
    # setpoints ahead of the sim are kept until their state comes
    for k in range(3, 8):
        pairing.add(sp(k / 10))
    assert [pairing.pair(int(k / 10 * S)).stamp_ns for k in range(3, 8)] == [
        int(k / 10 * S) for k in range(3, 8)]


def test_pairing_keeps_capacity_dropping_the_oldest_received():
    pairing = StampPairing(capacity=3)
    for k in (5, 1, 2):
        pairing.add(sp(k))
    pairing.add(sp(5, p=(1.0, 1.0, 1.0)))  # a re-sent stamp replaces, keeps its place
    pairing.add(sp(3))
    assert sorted(pairing.by_stamp) == [1 * S, 2 * S, 3 * S]  # 5 was received first
    assert pairing.pair(5 * S) is None
    assert pairing.pair(1 * S) is not None
    with pytest.raises(ValueError):
        StampPairing(capacity=0)
