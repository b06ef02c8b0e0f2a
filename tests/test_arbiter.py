"""The arbiter's forwarding and switch rules, without DDS; command_arbiter's table."""

from __future__ import annotations

import pytest

from cdpr_ros.control.arbiter import Arbiter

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
    assert "unknown controller 'nope'; known: pid, policy" in arb.refusal("nope", 0.0, 0.5)
    reason = arb.refusal("policy", 0.0, 0.5)
    assert reason and "has not published within 0.5 s" in reason  # never published
    arb.offer("policy", "q0", 0, 1.0)
    assert arb.refusal("policy", 1.5, 0.5) is None
    assert "not published within 0.5 s" in (arb.refusal("policy", 1.51, 0.5) or "")
    assert arb.refusal("policy", 1.51, 1.0) is None
    assert arb.refusal("pid", 99.0, 0.5) is None  # the active one: nothing to do


def test_switch_forwards_the_incoming_newest_command_at_once_and_nothing_of_the_old():
    arb = arbiter()
    arb.offer("pid", "p0", 0, 0.0)
    arb.offer("policy", "q1", 100 * MS, 0.1)
    assert arb.switch("policy", lockstep=True) == "q1"  # for an uncommanded stamp
    assert arb.active == "policy"
    assert arb.offer("pid", "p1", 100 * MS, 0.1) is None
    assert arb.offer("pid", "p2", 200 * MS, 0.2) is None  # the old one: never again
    assert arb.offer("policy", "q2", 200 * MS, 0.2) == "q2"
    assert arb.switch("policy", lockstep=True) is None  # already active


def test_lockstep_switch_forwards_nothing_for_a_stamp_already_commanded():
    arb = arbiter()
    arb.offer("policy", "q0", 0, 0.0)
    arb.offer("pid", "p0", 0, 0.0)
    assert arb.switch("policy", lockstep=True) is None  # stamp 0 was commanded by pid
    assert arb.offer("policy", "q0 again", 0, 0.05) is None
    assert arb.offer("policy", "q1", 100 * MS, 0.1) == "q1"


def test_real_time_switch_forwards_a_lagging_controllers_fresh_command_and_its_next_ones():
    arb = arbiter()
    arb.offer("policy", "q0", 0, 0.0)  # its phase lags pid's by 60 ms
    arb.offer("pid", "p0", 60 * MS, 0.06)
    assert arb.switch("policy", lockstep=False) == "q0"
    assert arb.offer("policy", "q1", 100 * MS, 0.1) == "q1"  # newer than q0: follows
    assert arb.offer("pid", "p1", 160 * MS, 0.16) is None


# ------------------------------------------------------------------------ the node's table
