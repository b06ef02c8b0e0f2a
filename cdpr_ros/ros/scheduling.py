"""The ``thread_priority`` parameter of the nodes that run a real-time loop.

Declared by a node's table (``... + SCHEDULING``) and applied once by
:func:`cdpr_ros.ros.runner.run_node` after the node is built (its DDS threads exist by then;
the executor's are started afterwards and inherit it). As in ros2_control, a priority the
process may not take is a warning, and the node runs on the normal scheduler.
"""

from __future__ import annotations

from rclpy.node import Node

from cdpr_ros.realtime import MAX_PRIORITY, set_fifo_priority
from cdpr_ros.ros.params import Param, ParameterTable

THREAD_PRIORITY = "thread_priority"
SCHEDULING = ParameterTable(
    Param(THREAD_PRIORITY, 0, "SCHED_FIFO priority of every thread of the node's process "
          "(1-99, as ros2_control's thread_priority; needs CAP_SYS_NICE or an rtprio limit); "
          "0 = the normal scheduler", low=0, high=MAX_PRIORITY, read_only=True),
)


def apply_thread_priority(node: Node) -> None:
    """Apply the node's ``thread_priority`` if it declares one and it is not 0."""
    if not node.has_parameter(THREAD_PRIORITY):
        return
    priority = int(node.get_parameter(THREAD_PRIORITY).value)
    if priority == 0:
        return
    try:
        threads = set_fifo_priority(priority)
    except PermissionError as exc:
        node.get_logger().warning(f"{THREAD_PRIORITY} {priority}: {exc}; running on the "
                                  "normal scheduler")
        return
    node.get_logger().info(f"SCHED_FIFO priority {priority} on {threads} threads")
