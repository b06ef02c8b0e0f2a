"""The ``service_introspection`` parameter: a node's services publish their calls as events
(``<service>/_service_event``, as ``ros2 service echo`` and ``bag_recorder`` with ``services``
read them).

Declared by a node's table (``... + INTROSPECTION``) and applied by
:func:`cdpr_ros.ros.runner.run_node` once the node is built, to every service it has then: its
own (start/stop, e-stop) and rclpy's parameter services, so a runtime switch of
``active_controller`` is in the bag as the set_parameters call that made it.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import qos_profile_services_default
from rclpy.service_introspection import ServiceIntrospectionState

from cdpr_ros.ros.params import Param, ParameterTable

SERVICE_INTROSPECTION = "service_introspection"
STATES = {"off": ServiceIntrospectionState.OFF,
          "metadata": ServiceIntrospectionState.METADATA,
          "contents": ServiceIntrospectionState.CONTENTS}
INTROSPECTION = ParameterTable(
    Param(SERVICE_INTROSPECTION, "off", "publish every service call as events on "
          "<service>/_service_event: metadata (who, when) or contents (and the request and "
          "response)", choices=tuple(STATES), read_only=True),
)


def apply_service_introspection(node: Node) -> None:
    """Turn on the node's ``service_introspection`` (if it declares one) for its services."""
    if not node.has_parameter(SERVICE_INTROSPECTION):
        return
    state = str(node.get_parameter(SERVICE_INTROSPECTION).value)
    if state == "off":
        return
    done, skipped = 0, []
    for service in node.services:
        try:
            service.configure_introspection(node.get_clock(), qos_profile_services_default,
                                            STATES[state])
            done += 1
        except Exception:  # rcl's own ~/get_type_description: no Python type support
            skipped.append(service.srv_name)
    node.get_logger().info(f"service introspection ({state}) on {done} services"
                           + (f" (not available on {', '.join(skipped)})" if skipped else ""))
