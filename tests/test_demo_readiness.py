"""The demo starts a segment only once every node has discovered its inputs (its own view)."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from cdpr_ros.orchestration.demo import recorded_topics, unready

TOPICS = recorded_topics("ppo_track")


def report(name: str, **values: int) -> tuple[float, DiagnosticArray]:
    status = DiagnosticStatus(name=name, values=[KeyValue(key=k, value=str(v))
                                                 for k, v in values.items()])
    return 0.0, DiagnosticArray(status=[status])


def test_ready_when_every_controller_sees_its_sources_and_the_recorder_records_all():
    diags = [report("cdpr/pid_controller", state_publishers=1, setpoint_publishers=1),
             report("cdpr/ppo_track", state_publishers=1, setpoint_publishers=2)]
    assert unready(diags, ["pid_controller", "ppo_track"], set(TOPICS), TOPICS) == []


def test_each_missing_input_is_named():
    diags = [report("cdpr/pid_controller", state_publishers=1, setpoint_publishers=1),
             report("cdpr/pid_controller", state_publishers=1, setpoint_publishers=0)]
    missing = unready(diags, ["pid_controller", "ppo_track"], set(TOPICS[1:]), TOPICS)
    assert missing == ["pid_controller: setpoint_publishers 0",  # the newest report counts
                       "ppo_track: no diagnostics yet",
                       f"bag_recorder: not subscribed to {TOPICS[0]}"]


def test_a_controller_that_does_not_report_its_sources_is_not_ready():
    diags = [report("cdpr/pid_controller", cycles=10)]
    assert unready(diags, ["pid_controller"], set(TOPICS), TOPICS) == [
        "pid_controller: state_publishers not reported",
        "pid_controller: setpoint_publishers not reported"]
