"""The graph's topic names and the QoS of each, chosen once for every node.

Topic names are relative, so a namespace or a remapping moves the whole graph.
"""

from __future__ import annotations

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
