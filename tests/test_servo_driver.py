"""servo_driver as a managed node over the simulated bus: lifecycle services, the calibration
check in activate, and the same safety boundary as sim_node (real processes, real DDS)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cdpr_ros.orchestration.graph import NodeProcess, wait_until

pytestmark = pytest.mark.ros

START = [0.5, 0.0, 1.0]


def lifecycle_state(client, node: str = "servo_driver") -> str:
    from lifecycle_msgs.srv import GetState

    return client.call(GetState, f"/{node}/get_state", GetState.Request()).current_state.label


def transition(client, label: str, node: str = "servo_driver") -> bool:
    """Request a transition by its label (configure, activate, ...); True if it succeeded."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    ids = {"configure": Transition.TRANSITION_CONFIGURE,
           "activate": Transition.TRANSITION_ACTIVATE,
           "deactivate": Transition.TRANSITION_DEACTIVATE,
           "cleanup": Transition.TRANSITION_CLEANUP}
    request = ChangeState.Request(transition=Transition(id=ids[label]))
    return bool(client.call(ChangeState, f"/{node}/change_state", request).success)


def statuses(diagnostics, name: str = "cdpr/servo_driver") -> list[dict[str, str]]:
    out = []
    for _, msg in list(diagnostics):
        for status in msg.status:
            if status.name == name:
                out.append(dict({kv.key: kv.value for kv in status.values},
                                _level=int(status.level[0]), _message=status.message))
    return out


def test_lifecycle_transitions_by_service(graph, client):
    from sensor_msgs.msg import JointState

    from cdpr_ros.ros.contract import CABLE_STATES_QOS, CABLE_STATES_TOPIC

    cables = client.collect(JointState, CABLE_STATES_TOPIC, CABLE_STATES_QOS)
    driver = graph.add(NodeProcess("servo_driver", params={"initial_position": START},
                                   log_dir=graph.log_dir, env=graph.env))
    wait_until(lambda: _answers(client), 30, "servo_driver's lifecycle services", graph)
    assert lifecycle_state(client) == "unconfigured"
    time.sleep(0.3)
    assert not cables  # nothing published before it is active
    assert transition(client, "configure") and lifecycle_state(client) == "inactive"
    time.sleep(0.3)
    assert not cables  # configured: the bus is open, nothing published yet
    assert transition(client, "activate") and lifecycle_state(client) == "active"
    wait_until(lambda: len(cables) > 20, 10, "cable states", graph)
    msg = cables[-1][1]
    assert list(msg.name) == ["cable_0", "cable_1", "cable_2", "cable_3"]
    from cdpr_ros.model.kinematics import cable_lengths
    from cdpr_ros.model.robot import load_robot

    expected = cable_lengths(load_robot("cdpr4").anchors, np.array(START))
    # drums held until the first command: the lengths are the calibration pose's
    np.testing.assert_allclose(msg.position, expected, atol=2 * 2 * np.pi * 0.05 / 4096)
    assert transition(client, "deactivate") and lifecycle_state(client) == "inactive"
    n = len(cables)
    time.sleep(0.3)
    assert len(cables) <= n + 1  # the loop stopped
    assert transition(client, "cleanup") and lifecycle_state(client) == "unconfigured"
    assert transition(client, "configure") and transition(client, "activate")
    assert driver.running
    assert driver.stop() == 0


def _answers(client) -> bool:
    try:
        return lifecycle_state(client) != ""
    except TimeoutError:
        return False


def test_activate_refuses_an_inconsistent_calibration(graph, client, tmp_path):
    """A calibration whose lengths fit no point (one cable 10 cm off): activate fails with the
    reason, the node stays inactive, no torque."""
    from cdpr_ros.hardware.drum import CableCalibration, Drum
    from cdpr_ros.model.robot import load_robot

    robot = load_robot("cdpr4")
    good = CableCalibration.from_known_position(robot.anchors, np.array(START), np.zeros(4),
                                                Drum(robot.drum_radius))
    bad = CableCalibration.from_dict(good.to_dict())
    data = bad.to_dict()
    data["cables"][2]["l0"] += 0.10
    path = tmp_path / "calibration.yaml"
    CableCalibration.from_dict(data).save(path)
    driver = graph.add(NodeProcess("servo_driver", params={
        "initial_position": START, "calibration_file": str(path)}, log_dir=graph.log_dir,
        env=graph.env))
    wait_until(lambda: _answers(client), 30, "servo_driver's lifecycle services", graph)
    assert transition(client, "configure")
    assert not transition(client, "activate")
    assert lifecycle_state(client) == "inactive"
    driver.stop()
    assert "calibration check failed" in driver.log() and "residual" in driver.log()


def test_watchdog_holds_when_the_controller_dies(graph, client):
    """The servo side behaves as sim_node does: the controller killed (-9) -> hold within
    three control periods, diagnostics ERROR; a new controller -> tracking resumes."""
    from cdpr_msgs.msg import EndEffectorState
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    from cdpr_ros.ros.contract import STATE_QOS, STATE_TOPIC

    period = 0.1
    states = client.collect(EndEffectorState, STATE_TOPIC, STATE_QOS)
    diagnostics = client.collect(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    common = {"log_dir": graph.log_dir, "env": graph.env}
    graph.add(NodeProcess("servo_driver", params={
        "initial_position": START, "autostart": True, "expected_command_period": period},
        **common))
    graph.add(NodeProcess("state_estimator", **common))
    pid_params = {"control_rate": 1 / period}
    pid = graph.add(NodeProcess("pid_controller", params=pid_params, **common))
    graph.add(NodeProcess("trajectory_publisher", params={"trajectory": "circle"},
                          **common))
    wait_until(lambda: len(states) > 50 and any(
        s.get("watchdog") == "armed" for s in statuses(diagnostics)), 60,
        "the loop to close", graph)
    time.sleep(2.0)
    moving = np.linalg.norm([states[-1][1].velocity.x, states[-1][1].velocity.y])
    assert moving > 0.1, "the circle should be under way"
    pid.proc.kill()
    pid.proc.wait()
    killed = time.monotonic()
    graph.nodes.remove(pid)  # the graph's check would call its death a failure

    def hold_reported() -> float | None:
        """When the first watchdog hold after the kill was reported (monotonic s)."""
        for t, m in list(diagnostics):
            for st in m.status:
                values = {kv.key: kv.value for kv in st.values}
                if (t > killed and st.name == "cdpr/servo_driver" and st.level[0] == 2
                        and values.get("watchdog") == "holding"):
                    return t
        return None

    wait_until(lambda: hold_reported() is not None, 5, "a watchdog hold", graph)
    held = hold_reported()
    assert held is not None and held - killed < 3 * period + 0.1
    time.sleep(0.5)
    recent = [m for t, m in states if t > held + 0.2]

    spread = np.ptp([[m.position.x, m.position.y, m.position.z] for m in recent], axis=0)
    assert recent and np.all(spread < 1e-3), spread  # the drums are locked
    graph.add(NodeProcess("pid_controller", params=pid_params, **common))
    wait_until(lambda: statuses(diagnostics)[-1]["watchdog"] == "armed", 30,
               "tracking to resume", graph)
