"""The state_estimator node with real rclpy over real DDS (isolated domain): cable states of a
known moving point in, EndEffectorState out with the same stamp; bad samples rejected, counted
on /diagnostics, and the node keeps running; an inconsistent calibration is a WARN."""

from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from cdpr_ros.model.kinematics import cable_lengths, jacobian
from cdpr_ros.model.robot import load_robot
from cdpr_ros.orchestration.graph import NodeProcess, wait_until
from cdpr_ros.ros.contract import CABLE_STATES_QOS, CABLE_STATES_TOPIC, STATE_TOPIC
from cdpr_ros.ros.conversions import ns_to_stamp, stamp_to_ns, xyz

pytestmark = pytest.mark.ros
ROBOT = load_robot()
A = ROBOT.anchors
NAMES = [f"cable_{i}" for i in range(4)]
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
T0 = 1_000 * 10**9  # the encoder clock's stamps: any clock, the node copies them
PERIOD_NS = 10_000_000  # 100 Hz
TENSIONS = [4.0, 5.0, 6.0, 7.0]


def moving_point(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The circle (r 0.3 m, 4 s) at sample ``k``: position, velocity."""
    w = 2 * np.pi / 4.0
    t = k * PERIOD_NS * 1e-9
    return (np.array([0.3 * np.cos(w * t), 0.3 * np.sin(w * t), 1.0]),
            np.array([-0.3 * w * np.sin(w * t), 0.3 * w * np.cos(w * t), 0.0]))


def sample(k: int, lengths=None, names=NAMES, rates=True) -> JointState:
    p, v = moving_point(k)
    msg = JointState(name=list(names))
    msg.header.stamp = ns_to_stamp(T0 + k * PERIOD_NS, Time)
    msg.position = [float(x) for x in (cable_lengths(A, p) if lengths is None else lengths)]
    msg.velocity = [float(x) for x in jacobian(A, p) @ v] if rates else []
    msg.effort = TENSIONS
    return msg


def status_of(diags: list) -> tuple[int, str, dict[str, str]]:
    for _, msg in reversed(diags):
        for status in msg.status:
            if status.name == "cdpr/state_estimator":
                return status.level[0], status.message, {kv.key: kv.value for kv in status.values}
    return -1, "", {}


def test_estimates_keep_the_stamp_and_bad_samples_are_counted(graph, client):
    states = client.collect(EndEffectorState, STATE_TOPIC, DEEP)
    diags = client.collect(DiagnosticArray, "/diagnostics", DEEP)
    pub = client.publisher(JointState, CABLE_STATES_TOPIC, CABLE_STATES_QOS)
    graph.add(NodeProcess("state_estimator", env=graph.env, log_dir=graph.log_dir))
    wait_until(lambda: pub.get_subscription_count() > 0
               and client.node.count_publishers("/" + STATE_TOPIC) > 0, 60,
               "the state_estimator's subscription and publisher", graph)
    time.sleep(0.5)  # our subscription matched from the node's side too
    wait_until(lambda: status_of(diags)[0] == DiagnosticStatus.STALE[0], 5,
               "STALE before any cable state", graph)

    good: dict[int, int] = {}  # stamp ns -> sample index
    bad = {
        40: sample(40, lengths=[2.0, 2.0, 2.0]),  # 3 lengths for 4 cables
        41: sample(41, lengths=[2.0, float("nan"), 2.0, 2.0]),
        42: sample(42, names=["a", "b", "c", "d"]),
        43: sample(43, lengths=[2.0, 2.0, 2.0, -1.0]),
    }
    for k in range(100):
        msg = bad.get(k) or sample(k, rates=k >= 10)  # the first 10 without rates
        if k not in bad:
            good[stamp_to_ns(msg.header.stamp)] = k
        pub.publish(msg)
        if k == 50:  # bytes that are no JointState (the estimator reads the raw bytes)
            pub.publish(serialize_message(msg)[:20])
        time.sleep(0.004)
    wait_until(lambda: len(states) >= len(good), 10, f"{len(good)} states", graph)
    time.sleep(0.3)
    got = {stamp_to_ns(m.header.stamp): m for _, m in states}
    assert set(got) == set(good), "a state per good sample, with its stamp, and none else"
    for stamp, k in good.items():
        m = got[stamp]
        p, v = moving_point(k)
        assert m.header.frame_id == "world"
        np.testing.assert_allclose(xyz(m.position), p, atol=1e-9)
        np.testing.assert_allclose(m.cable_lengths, cable_lengths(A, p), atol=1e-12)
        np.testing.assert_array_equal(m.tensions, TENSIONS)
        if k >= 12:  # exact length rates fused: the velocity follows at once
            np.testing.assert_allclose(xyz(m.velocity), v, atol=2e-3)

    def counted() -> bool:
        _, _, values = status_of(diags)
        return values.get("rejected") == "5"

    wait_until(counted, 5, "5 rejected samples on /diagnostics", graph)
    level, message, values = status_of(diags)
    assert level == DiagnosticStatus.WARN[0], message
    assert "5 samples rejected" in message
    assert (values["rejected_wrong_length"], values["rejected_invalid_length"],
            values["rejected_names"], values["rejected_malformed"]) == ("1", "2", "1", "1")
    assert values["estimates"] == str(len(good)) and values["samples"] == "101"
    assert float(values["solve_time_p99_us"]) > 0
    graph.check_running()

    # Still running and estimating; then lengths that do not fit the geometry: WARN residual.
    before = len(states)
    for k in range(100, 130):
        lengths = cable_lengths(A, moving_point(k)[0]) + [0.03, 0.0, 0.0, 0.0]
        pub.publish(sample(k, lengths=lengths))
        time.sleep(0.004)
    wait_until(lambda: len(states) >= before + 30, 10, "states after the bad samples", graph)
    wait_until(lambda: "residual" in status_of(diags)[1], 5, "a residual WARN", graph)
    level, message, values = status_of(diags)
    assert level == DiagnosticStatus.WARN[0]
    assert float(values["residual_rms_max_m"]) > 0.005, values
    graph.check_running()
