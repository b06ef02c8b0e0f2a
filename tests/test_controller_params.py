"""Parameters of pid_controller, policy_controller and trajectory_publisher: one table each,
checks with the reason, application after commit.

The node tests build the real nodes in this process (a private rclpy context on the isolated
domain); nothing is spun, set_parameters runs the callbacks directly.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ros.control.gains import load_gains
from cdpr_ros.nodes import pid_controller, policy_controller, trajectory_publisher
from cdpr_ros.reference.trajectories import waypoints


def test_tables_share_the_controller_base_and_name_their_choices():
    base = ("robot", "control_rate", "trigger", "output_topic", "thread_priority",
            "controller_name")
    for table in (pid_controller.PARAMETERS, policy_controller.PARAMETERS):
        assert tuple(table.params)[:6] == base
        assert table["trigger"].choices == ("timer", "state")
    assert pid_controller.PARAMETERS["controller_name"].default == "pid"
    assert policy_controller.PARAMETERS["controller_name"].default == "policy"
    assert pid_controller.PARAMETERS["mapping"].choices == ("distribution", "transpose")
    traj = trajectory_publisher.PARAMETERS
    assert traj["trajectory"].choices == ("circle", "spiral1", "spiral2", "point", "hold")
    assert traj["mode"].choices == ("timed", "waypoint")
    units = {"control_rate": "Hz", "kp": "N/m", "ki": "N/(m s)", "kd": "N s/m", "i_limit": "N"}
    for name, unit in units.items():
        assert pid_controller.PARAMETERS[name].unit == unit
    for name, unit in {"period": "s", "ramp": "s", "centre": "m", "radius": "m", "goal": "m",
                       "rate": "Hz", "tolerance": "m", "waypoint_budget": "s"}.items():
        assert traj[name].unit == unit


# ------------------------------------------------------------------------ the nodes
@pytest.fixture
def ctx():
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def param(name, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


def results(node, *params, atomic=False):
    if atomic:
        r = node.set_parameters_atomically(list(params))
        return [(r.successful, r.reason)]
    return [(r.successful, r.reason) for r in node.set_parameters(list(params))]


@pytest.mark.ros
@pytest.mark.parametrize("cls, name, value, match", [
    ("pid", "trigger", "clock", "trigger"),
    ("pid", "gains_file", "/no/such/gains.yaml", "gains_file.*/no/such/gains.yaml"),
    ("pid", "robot", "no_such_robot", "robot"),
    ("policy", "policy", "no_such_policy", "policy.*no policy named"),
    ("traj", "centre", [1.0, 2.0], "centre needs 3 values"),
    ("traj", "mode", "sideways", "mode"),
    ("traj", "ramp", 40.0, "ramp"),
])
def test_start_up_errors_name_the_parameter(ctx, cls, name, value, match):
    node_class = {"pid": pid_controller.PIDControllerNode,
                  "policy": policy_controller.PolicyControllerNode,
                  "traj": trajectory_publisher.TrajectoryPublisher}[cls]
    with pytest.raises(ValueError, match=match):
        node_class(context=ctx, parameter_overrides=[param(name, value)])


@pytest.mark.ros
def test_pid_gains_follow_committed_parameters(ctx):
    node = pid_controller.PIDControllerNode(context=ctx)
    try:
        assert node.pid.gains == load_gains(None, 0.1)
        (ok, reason), = results(node, param("kp", 3.0))
        assert not ok and "use_tuned_gains" in reason
        assert results(node, param("use_tuned_gains", False), param("kp", 3.0),
                       atomic=True) == [(True, "")]
        assert (node.pid.gains.kp, node.pid.gains.ki) == (3.0, 6.5)  # manual gains
        assert results(node, param("use_tuned_gains", True), param("control_rate", 20.0)) == [
            (True, ""), (True, "")]
        assert node.dt == 0.05 and node.pid.gains == load_gains(None, 0.05)
        (ok, reason), = results(node, param("mapping", "sideways"))
        assert not ok and "mapping must be one of distribution, transpose" in reason
        assert node.pid.gains.mapping == "distribution"
        assert results(node, param("controller_name", "pid_b")) == [(True, "")]
        assert node.controller_name == "pid_b"
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_trajectory_publisher_checks_and_applies(ctx):
    node = trajectory_publisher.TrajectoryPublisher(context=ctx)
    try:
        assert node.sequencer is None and node.segment == 1
        (ok, reason), = results(node, param("trajectory", "zigzag"))
        assert not ok and "unknown trajectory 'zigzag'" in reason
        (ok, reason), = results(node, param("ramp", 20.0))
        assert not ok and "too long" in reason
        assert node.values["ramp"] == 2.0
        assert results(node, param("mode", "waypoint")) == [(True, "")]
        assert node.segment == 2  # one restart, one new segment
        np.testing.assert_array_equal(node.sequencer.points, waypoints("circle"))
        assert node.sequencer.index == 1
        assert results(node, param("tolerance", 0.05), param("waypoint_budget", 1.5)) == [
            (True, ""), (True, "")]
        assert (node.sequencer.tolerance, node.sequencer.budget) == (0.05, 1_500_000_000)
        assert results(node, param("running", False)) == [(True, "")]
        node.restart()
        assert node.running and node.get_parameter("running").value
        assert node.segment == 3
    finally:
        node.destroy_node()
