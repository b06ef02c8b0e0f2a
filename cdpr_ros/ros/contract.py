"""The graph's topic names and the QoS of each, chosen once for every node.

Topic names are relative, so a namespace or a remapping moves the whole graph.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

STATE_TOPIC = "cdpr/state"
COMMAND_TOPIC = "cdpr/cable_forces"
SETPOINT_TOPIC = "cdpr/setpoint"
MARKERS_TOPIC = "cdpr/markers"
ESTOP_TOPIC = "cdpr/estop"  # std_msgs/Bool: true latches the robot's e-stop (reset: a service)

# State: reliable so lockstep never loses a period; keep-last 5 = 50 ms at 100 Hz, enough for a
# controller that only wants the newest sample, bounded so a stalled reader never lags.
STATE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Commands: reliable, a few periods deep; the robot holds the newest.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Setpoints: reliable and transient-local (latched), so a controller started late still gets
# the current waypoint.
SETPOINT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
MARKER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# E-stop: reliable, a few deep, so a press in a burst of traffic is never dropped.
ESTOP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)

# Cable states (sensor_msgs/JointState), from the servo driver to the state estimator: names
# cable_0 .. cable_{n-1} in cable order, position = cable length (m), velocity = length rate
# (m/s), effort = tension (N); header.stamp = when the encoders were sampled. The QoS is
# STATE_QOS's, for the same reasons: each sample becomes one EndEffectorState, so a lost sample
# is a lost state (in lockstep, a lost period): reliable; keep-last 5 = 50 ms at 100 Hz, so a
# stalled estimator resumes on recent samples, never on a backlog.
CABLE_STATES_TOPIC = "cdpr/cable_states"
CABLE_STATES_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST,
                              durability=DurabilityPolicy.VOLATILE)

# The end effector's pose and twist (nav_msgs/Odometry), beside each state: the same stamp as
# the cdpr/state it goes with, header.frame_id = the robot's frame, child_frame_id =
# "end_effector"; pose = position and orientation (identity for a point mass), twist in the
# child frame (REP 105 / nav_msgs: linear = R^T v, angular = body rates). The QoS is
# STATE_QOS's: one message per state, so a consumer pairing the two by stamp (lockstep: one
# per period) must lose none: reliable; keep-last 5, so a stalled reader never lags behind.
ODOMETRY_TOPIC = "cdpr/odometry"
ODOMETRY_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
ODOMETRY_CHILD_FRAME = "end_effector"


def adapted_qos(offered: Sequence[Any], depth: int) -> QoSProfile:
    """A subscription's QoS for a topic others publish (rosbag2's adaptation, used by the bag
    recorder and the Foxglove bridge): reliable / transient-local only if every publisher in
    ``offered`` (their QoS profiles) offers it, so it matches them all; keep-last ``depth``."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
