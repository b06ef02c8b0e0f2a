"""The arbiter's forwarding and switch rules, without DDS; command_arbiter's table."""

from __future__ import annotations

import pytest

from cdpr_ros.control.arbiter import Arbiter, Level, Offered

MS = 10**6


def arbiter() -> Arbiter[str]:
    return Arbiter(["pid", "policy"], "pid")


@pytest.mark.parametrize(("names", "active", "word"), [
    ([], "pid", "controllers"), (["pid", "pid"], "pid", "controllers"),
    (["pid", "policy"], "trpo", "active_controller")])
def test_bad_start_up_values_raise_naming_the_parameter(names, active, word):
    with pytest.raises(ValueError, match=word):
        Arbiter(names, active)


def test_only_the_active_controllers_newer_stamps_are_forwarded():
    arb = arbiter()
    assert arb.offer("pid", "p0", 0, 0.0) == "p0"
    assert arb.offer("policy", "q0", 0, 0.0) is None  # standby
    assert arb.offer("pid", "p0 again", 0, 0.01) is None  # not newer
    assert arb.offer("pid", "p1", 100 * MS, 0.1) == "p1"
    assert arb.offer("pid", "late", 50 * MS, 0.11) is None


def test_unknown_names_and_silent_controllers_are_refused_with_the_reason():
    arb = arbiter()
    assert "unknown controller 'nope'; known: pid, policy" in arb.refusal("nope", 0.0)
    assert "has not published" in (arb.refusal("policy", 0.0) or "")  # never published
    arb.offer("policy", "q0", 0, 0.9)
    assert "too few commands" in (arb.refusal("policy", 0.9) or "")  # its period is unknown
    arb.offer("policy", "q1", 100 * MS, 1.0)  # period 0.1 s: fresh for 0.2 s
    assert arb.refusal("policy", 1.2) is None
    reason = arb.refusal("policy", 1.21) or ""
    assert "not published for 0.210 s (> 2 of its periods of 0.100 s" in reason
    arb.stale_periods = 10.0  # 1 s, but never past max_command_age
    assert arb.refusal("policy", 1.5) is None
    assert "max_command_age 0.5 s" in (arb.refusal("policy", 1.51) or "")
    assert arb.refusal("pid", 99.0) is None  # the active one: nothing to do


def test_switch_forwards_the_incoming_newest_command_at_once_and_nothing_of_the_old():
    arb = arbiter()
    arb.offer("pid", "p0", 0, 0.0)
    arb.offer("policy", "q1", 100 * MS, 0.1)
    assert arb.switch("policy", 0.1) == "q1"  # for an uncommanded stamp
    assert arb.active == "policy"
    assert arb.offer("pid", "p1", 100 * MS, 0.1) is None
    assert arb.offer("pid", "p2", 200 * MS, 0.2) is None  # the old one: never again
    assert arb.offer("policy", "q2", 200 * MS, 0.2) == "q2"
    assert arb.switch("policy", 0.1) is None  # already active


def test_a_switch_forwards_nothing_for_a_stamp_already_commanded():
    arb = arbiter()
    arb.offer("policy", "q0", 0, 0.0)
    arb.offer("pid", "p0", 0, 0.0)
    assert arb.switch("policy", 0.1) is None  # stamp 0 was commanded by pid
    assert arb.offer("policy", "q0 again", 0, 0.05) is None
    assert arb.offer("policy", "q1", 100 * MS, 0.1) == "q1"


def test_a_lagging_controller_is_forwarded_from_its_next_command_none_older_than_the_last():
    """The robot refuses a command older than the last it applied: none is sent."""
    arb = arbiter()
    arb.offer("policy", "q0", 0, 0.0)  # its phase lags pid's by 60 ms
    arb.offer("pid", "p0", 60 * MS, 0.06)
    assert arb.switch("policy", 0.06) is None
    assert arb.offer("policy", "q1", 100 * MS, 0.1) == "q1"  # newer than p0: follows
    assert arb.offer("pid", "p1", 160 * MS, 0.16) is None


# ------------------------------------------------------------------------ the node's table


# --------------------------------------------------------------- freshness, failover, reports
P = 0.1  # the controllers' period here (10 Hz)


def running(fallbacks=("pid_b",), until: float = 1.0, **kw) -> Arbiter[str]:
    """pid active, pid_b and policy in standby, all sending at 10 Hz from 0 to ``until``."""
    arb: Arbiter[str] = Arbiter(["pid", "pid_b", "policy"], "pid", list(fallbacks), **kw)
    for k in range(round(until / P) + 1):
        for name in ("pid", "pid_b", "policy"):
            arb.offer(name, f"{name}{k}", k * 100 * MS, k * P)
    return arb


def test_fallbacks_must_be_known_distinct_controllers():
    for bad in (["nope"], ["pid_b", "pid_b"]):
        with pytest.raises(ValueError, match="fallback_controllers"):
            Arbiter(["pid", "pid_b"], "pid", bad)


def test_a_switch_is_judged_against_the_targets_own_period_not_only_max_command_age():
    """Before: anything heard within max_command_age (0.5 s) was switchable, dead or not."""
    arb = running(until=1.0)
    arb.offer("pid", "pid11", 1100 * MS, 1.1)  # pid_b died just after its command at 1.0
    assert arb.refusal("pid_b", 1.15) is None  # within 2 periods: looks alive
    reason = arb.refusal("pid_b", 1.25) or ""  # 2.5 of its periods silent: dead
    assert "not published for 0.250 s" in reason and "is it running?" in reason


def test_a_switch_to_a_controller_dead_for_less_than_a_period_is_undone():
    """The issue's probe: switched 5 ms after it died; the switch is not confirmed -> back."""
    arb = running(until=1.0)
    assert arb.refusal("pid_b", 1.005) is None
    assert arb.switch("pid_b", 1.005) is None  # pid already commanded stamp 10
    arb.offer("pid", "pid11", 1100 * MS, 1.1)  # pid lives on, pid_b sends nothing
    assert arb.check(1.2, lockstep=False) is None  # its window: 2 periods from the switch
    change = arb.check(1.21, lockstep=False)
    assert change is not None and (change.kind, change.old, change.new) == ("revert", "pid_b",
                                                                           "pid")
    assert change.command == "pid11" and arb.active == "pid" and arb.forwarding
    assert "not confirmed" in change.reason
    level, message, _ = arb.health(1.21)
    assert level == Level.WARN and "forwarding 'pid': switch to 'pid_b' not confirmed" in message


def test_a_confirmed_switch_stays():
    arb = running(until=1.0)
    arb.switch("pid_b", 1.005)
    assert arb.offer("pid_b", "pid_b11", 1100 * MS, 1.1) == "pid_b11"
    assert arb.check(1.3, lockstep=False) is None and arb.active == "pid_b"
    assert arb.health(1.3)[0] == Level.OK


def test_a_switch_from_outside_clears_the_warning():
    arb = running(until=1.0)
    arb.switch("pid_b", 1.005)
    arb.offer("pid", "pid11", 1100 * MS, 1.1)
    assert arb.check(1.21, lockstep=False).kind == "revert"  # type: ignore[union-attr]
    assert arb.health(1.21)[0] == Level.WARN
    arb.switch("pid", 1.22)  # the operator acknowledges: pid it is
    assert arb.health(1.22)[0] == Level.OK


def test_silent_active_fails_over_to_the_first_fresh_fallback_after_max_command_age():
    arb = running(fallbacks=["policy", "pid_b"], until=1.0)
    arb.tracks["policy"].latest = Offered("old", 0, 0.0)  # policy: silent since 0
    for k in range(11, 16):  # pid dead after 1.0; pid_b lives on
        assert arb.offer("pid_b", f"pid_b{k}", k * 100 * MS, k * P) is None
        assert arb.check(k * P, lockstep=False) is None
    change = arb.check(1.51, lockstep=False)  # pid silent for 0.51 s > 0.5
    assert change is not None and (change.kind, change.old, change.new) == ("failover", "pid",
                                                                           "pid_b")
    assert change.command == "pid_b15" and arb.active == "pid_b" and arb.requested == "pid"
    assert "'pid' silent for 0.510 s" in change.reason
    assert arb.offer("pid_b", "pid_b16", 1600 * MS, 1.6) == "pid_b16"
    level, message, values = arb.health(1.6)
    assert level == Level.WARN and "failed over to 'pid_b'" in message
    assert values["forwarding"] == "pid_b" and values["requested"] == "pid"


def test_no_fresh_fallback_stops_forwarding_until_someone_is_fresh():
    arb = running(until=1.0)  # every controller dies at 1.0
    change = arb.check(1.51, lockstep=False)
    assert change is not None and (change.kind, change.new) == ("stop", None)
    assert "no fresh fallback among 'pid_b'" in change.reason
    assert arb.forwarding_to is None and arb.check(1.6, lockstep=False) is None  # said once
    level, message, values = arb.health(1.6)
    assert level == Level.ERROR and message.startswith("nothing forwarded") and \
        values["forwarding"] == ""
    arb.offer("pid_b", "b20", 2000 * MS, 2.0)  # pid_b restarted: fresh after two commands
    arb.offer("pid_b", "b21", 2100 * MS, 2.1)
    change = arb.check(2.12, lockstep=False)
    assert change is not None and (change.kind, change.new, change.command) == \
        ("failover", "pid_b", "b21")


def test_without_fallbacks_nothing_is_forwarded_until_the_active_sends_again():
    arb = running(fallbacks=(), until=1.0)
    change = arb.check(1.6, lockstep=False)
    assert change is not None and change.kind == "stop" and "no fallback_controllers" in \
        change.reason
    assert arb.offer("pid", "p30", 3000 * MS, 3.0) == "p30" and arb.forwarding_to == "pid"
    assert arb.health(3.0)[0] == Level.OK


def test_a_silent_fallback_that_is_active_says_so():
    arb = running(until=1.0)
    arb.tracks["pid"].latest = Offered("old", 0, 0.0)
    arb._take("pid_b", 1.0)
    change = arb.check(1.51, lockstep=False)
    assert change is not None and "no fresh fallback (the only one is 'pid_b' itself)" in \
        change.reason


def test_at_start_up_the_active_controller_is_awaited_before_its_silence_counts():
    """Discovery can take longer than max_command_age: no start-up failover to whoever is
    discovered first."""
    arb: Arbiter[str] = Arbiter(["pid", "pid_b"], "pid", ["pid_b"], now=10.0)
    arb.offer("pid_b", "b0", 0, 10.0)
    arb.offer("pid_b", "b1", 100 * MS, 10.1)
    assert arb.check(13.0, lockstep=False) is None
    level, message, _ = arb.health(13.0)
    assert level == Level.WARN and message == "waiting for the first command from 'pid'"
    assert arb.offer("pid", "p0", 100 * MS, 13.0) == "p0"
    assert arb.health(13.0)[0] == Level.OK
    arb.offer("pid_b", "b34", 3400 * MS, 13.4)
    arb.offer("pid_b", "b35", 3500 * MS, 13.5)
    assert arb.check(13.5, lockstep=False) is None
    assert arb.check(13.51, lockstep=False).kind == "failover"  # type: ignore[union-attr]


def test_lockstep_fails_over_only_to_a_controller_that_answered_the_waited_for_state():
    arb = running(until=1.0)  # stamps 0..10 forwarded from pid
    assert arb.check(2.0, lockstep=True).kind == "stop"  # type: ignore[union-attr]
    arb = running(until=1.0)
    arb.offer("pid_b", "b11", 1100 * MS, 1.01)  # pid_b answered state 11, pid did not
    change = arb.check(1.6, lockstep=True)
    assert change is not None and (change.kind, change.new, change.command) == \
        ("failover", "pid_b", "b11")


def test_lockstep_freshness_is_lag_behind_the_robot_in_stamp_steps():
    arb = running(until=1.0)
    for k in range(11, 14):
        arb.offer("pid", f"pid{k}", k * 100 * MS, 5.0 + k)  # wall time means nothing here
    reason = arb.refusal("policy", 99.0, lockstep=True) or ""
    assert "lags the robot by 0.300 s of sim time" in reason
    arb.offer("policy", "q12", 1200 * MS, 99.0)
    assert arb.refusal("policy", 99.0, lockstep=True) is None
