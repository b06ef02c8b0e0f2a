"""The safety layer's core classes without DDS: acceptance, watchdog, e-stop, workspace guard,
the recent-window status and the supervisor that combines them; the steppers' brakes."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.robot import load_robot
from cdpr_ros.safety.acceptance import AcceptanceConfig, CommandAcceptance, Reason
from cdpr_ros.safety.estop import EStop
from cdpr_ros.safety.status import Level, RecentWindow, level_of
from cdpr_ros.safety.supervisor import SafetySupervisor
from cdpr_ros.safety.watchdog import Watchdog
from cdpr_ros.safety.workspace import WorkspaceGuard
from cdpr_ros.simulation.steppers import LockstepStepper, RealTimeStepper

ROBOT = load_robot()
S = 10**9
NOW = 1000 * S
HOLD = [5.0, 5.0, 5.0, 5.0]


def acceptance(**kw) -> CommandAcceptance:
    return CommandAcceptance(AcceptanceConfig(4, 0.0, 15.0, **kw))


@pytest.mark.parametrize("tensions, stamp, reason", [
    ([1.0] * 3, NOW, Reason.LENGTH),
    ([1.0] * 5, NOW, Reason.LENGTH),
    ([float("nan"), 1.0, 1.0, 1.0], NOW, Reason.NON_FINITE),
    ([1.0, float("inf"), 1.0, 1.0], NOW, Reason.NON_FINITE),
    ([-1.0] * 4, NOW, Reason.OUT_OF_RANGE),  # not "drop the load"
    ([20.0, 5.0, 5.0, 5.0], NOW, Reason.OUT_OF_RANGE),
    (HOLD, 0, Reason.STALE),  # stamp 0
    (HOLD, NOW - 3600 * S, Reason.STALE),  # an hour old
    (HOLD, NOW + 3600 * S, Reason.FUTURE),  # an hour ahead
])
def test_bad_commands_are_rejected_and_counted_by_reason(tensions, stamp, reason):
    acc = acceptance()
    verdict = acc.check(tensions, stamp, NOW)
    assert verdict.tensions is None and verdict.reason is reason
    assert acc.counts.rejected[reason] == 1 and acc.counts.rejected_total == 1
    assert acc.counts.accepted == 0


def test_age_and_future_limits_are_the_configured_ones():
    acc = acceptance(max_command_age=0.5, future_tolerance=0.05)
    assert acc.check(HOLD, NOW - int(0.49 * S), NOW).tensions is not None
    assert acc.check(HOLD, NOW + int(0.04 * S), NOW).tensions is not None
    acc.forget()
    assert acc.check(HOLD, NOW + int(0.06 * S), NOW).reason is Reason.FUTURE
    assert acc.check(HOLD, NOW - int(0.51 * S), NOW).reason is Reason.STALE
    off = acceptance(max_command_age=0.0)
    assert off.check(HOLD, 0, NOW).tensions is not None  # age check off


def test_a_command_older_than_the_last_applied_is_rejected_equal_is_not():
    acc = acceptance()
    assert acc.check(HOLD, NOW - 10**7, NOW).tensions is not None
    assert acc.check(HOLD, NOW - 2 * 10**7, NOW).reason is Reason.OLDER
    assert acc.check(HOLD, NOW - 10**7, NOW).tensions is not None
    assert acc.counts.accepted == 2 and acc.counts.rejected[Reason.OLDER] == 1


def test_within_the_clip_tolerance_is_clipped_beyond_it_rejected():
    acc = acceptance(clip_tolerance=0.01)
    verdict = acc.check([15.005, -0.005, 5.0, 5.0], NOW, NOW)
    np.testing.assert_array_equal(verdict.tensions, [15.0, 0.0, 5.0, 5.0])
    assert verdict.clipped and acc.counts.clipped == 1
    assert acc.check([15.02, 5.0, 5.0, 5.0], NOW, NOW).reason is Reason.OUT_OF_RANGE
    assert acc.check([5.0, -0.02, 5.0, 5.0], NOW, NOW).reason is Reason.OUT_OF_RANGE


def test_rate_limit_bounds_the_change_over_the_stamp_difference():
    acc = acceptance(rate_limit=10.0)
    acc.check(HOLD, NOW, NOW)
    verdict = acc.check([15.0, 0.0, 5.5, 5.0], NOW + S // 10, NOW + S // 10)  # 1 N in 0.1 s
    np.testing.assert_allclose(verdict.tensions, [6.0, 4.0, 5.5, 5.0])
    assert verdict.rate_limited and acc.counts.rate_limited == 1


def test_lockstep_accepts_only_the_current_step_stamp():
    acc = acceptance()
    assert acc.check(HOLD, 100, 0, expected_ns=0).reason is Reason.WRONG_STAMP
    assert acc.check(HOLD, 0, 0, expected_ns=0).tensions is not None  # no age check there
    assert acc.counts.accepted == 1 and acc.counts.rejected[Reason.WRONG_STAMP] == 1


def test_bad_acceptance_config_names_the_field():
    with pytest.raises(ValueError, match="max_command_age"):
        AcceptanceConfig(4, 0.0, 15.0, max_command_age=float("nan"))


def test_watchdog_trips_after_the_timeout_and_resumes_after_n_consecutive_commands():
    dog = Watchdog(0.25, resume_after=3)
    assert not dog.check(100.0)  # not armed before the first command
    dog.on_valid(0.0)
    assert not dog.check(0.2)
    assert dog.check(0.26) and dog.holding and dog.trips == 1
    assert not dog.check(0.3)  # one trip per hold
    assert [dog.on_valid(t) for t in (1.0, 1.1)] == [False, False]
    assert not dog.on_valid(1.5)  # 0.4 s after the previous: the streak starts again
    assert [dog.on_valid(t) for t in (1.6, 1.7)] == [False, True]
    assert not dog.holding


def test_watchdog_off_and_disarm():
    dog = Watchdog(0.0)
    dog.on_valid(0.0)
    assert not dog.check(1e6)
    dog = Watchdog(0.1)
    dog.on_valid(0.0)
    dog.disarm()
    assert not dog.armed and not dog.check(10.0)
    with pytest.raises(ValueError, match="timeout"):
        Watchdog(-1.0)


def test_estop_latches_until_reset():
    stop = EStop()
    assert stop.trigger("topic") and not stop.trigger("service")
    assert stop.latched and stop.reason == "topic" and stop.count == 2
    assert stop.reset() and not stop.latched and not stop.reset()


def test_workspace_guard_stops_at_the_margin_box_and_latches():
    guard = WorkspaceGuard(ROBOT.workspace, 0.1)
    assert guard.check(np.array([0.0, 0.0, 1.0])) is None
    stop = guard.check(np.array([0.0, 0.0, -588.0]))
    np.testing.assert_allclose(stop, [0.0, 0.0, ROBOT.workspace.low[2] - 0.1])
    assert guard.tripped and "z=-588.000" in guard.reason and guard.trips == 1
    assert guard.clear() and not guard.tripped
    with pytest.raises(ValueError, match="margin"):
        WorkspaceGuard(ROBOT.workspace, -0.1)


def test_status_window_is_not_sticky():
    window = RecentWindow(2.0)
    counts = {"commands": 0, "rejected": 0, "gaps": 0}
    assert level_of([], window.update(0.0, counts))[0] is Level.STALE  # no command yet
    counts = {"commands": 10, "rejected": 0, "gaps": 0}
    assert level_of([], window.update(1.0, counts))[0] is Level.OK
    counts = {"commands": 20, "rejected": 5, "gaps": 0}
    level, message = level_of([], window.update(2.0, counts))
    assert level is Level.WARN and "5 rejected" in message
    counts = {"commands": 40, "rejected": 5, "gaps": 0}
    window.update(3.0, counts)
    counts = {"commands": 60, "rejected": 5, "gaps": 0}
    assert level_of([], window.update(4.5, counts))[0] is Level.OK  # 2.5 s later: cleared
    assert level_of(["e-stop"], {"commands": 1})[0] is Level.ERROR


def supervisor(timeout: float = 0.25) -> SafetySupervisor:
    return SafetySupervisor(acceptance(), Watchdog(timeout, 2),
                            WorkspaceGuard(ROBOT.workspace, 0.1))


def test_supervisor_lets_nothing_through_while_held():
    sup = supervisor()
    assert sup.on_command(HOLD, NOW, NOW, 0.0) is not None
    assert sup.on_command([-1.0] * 4, NOW, NOW, 0.1) is None  # rejected: watchdog not fed
    assert sup.tick(0.3) and sup.holding and "watchdog" in sup.take_events()[0][1]
    assert sup.on_command(HOLD, NOW + 1, NOW + 1, 0.4) is None  # 1 of 2
    assert sup.on_command(HOLD, NOW + 2, NOW + 2, 0.5) is not None  # 2 of 2: resumed
    assert sup.trigger_estop("test") and sup.holding
    assert sup.on_command(HOLD, NOW + 3, NOW + 3, 0.6) is None
    assert sup.reset_faults() == "e-stop" and not sup.holding
    assert sup.on_command(HOLD, NOW + 4, NOW + 4, 0.7) is not None
    counts = sup.counts()
    assert counts["rejected_out_of_range"] == 1 and counts["watchdog_trips"] == 1
    assert counts["estops"] == 1 and counts["commands"] == 5


def test_steppers_brake_where_they_are_and_release_on_the_next_command():
    plant = Plant(ROBOT, 1, "fine", 1e-3)
    plant.reset(np.array([[0.5, 0.0, 1.0]]))
    stepper = RealTimeStepper(plant, 0, hold_until_first_command=False)
    stepper.on_command(np.zeros(4), 0, 0.0)
    stepper.integrate_to(S // 5)  # falling
    at = plant.position[0].copy()
    stepper.brake()
    stepper.integrate_to(S)
    np.testing.assert_array_equal(plant.position[0], at)
    np.testing.assert_array_equal(plant.velocity[0], 0.0)
    stepper.on_command(np.array(HOLD), S, 1.0)
    assert not stepper.braked
    lock = LockstepStepper(plant, S // 10, 1.0, 0.0)
    lock.brake(at=np.array([0.0, 0.0, 0.5]))
    lock.started = True
    assert lock.tick(1.5).name == "TIMEOUT"  # time goes on, the plant does not move
    assert lock.sim_ns == S // 10
    np.testing.assert_array_equal(plant.position[0], [0.0, 0.0, 0.5])
