"""``command_arbiter``: forwards the active controller's commands to the robot.

Every controller in ``controllers`` runs all the time (hot standby, so the incoming one is warm)
and publishes on ``cdpr/<name>/cable_forces``; the arbiter forwards only the active one's
commands to ``cdpr/cable_forces``. Setting ``active_controller`` switches at once, by the rules
of :class:`cdpr_ros.control.arbiter.Arbiter`: an unknown name, or a controller that has not
published within ``max_command_age``, is rejected with the reason and the old controller stays;
on an accepted switch the incoming controller's newest command is forwarded at once if it is
fresh (in lockstep: if it is for a state the robot has not been commanded for), and nothing
from the old controller after it.

Compared with ros2_control's controller switch (deactivate the old, activate the new within
one update cycle) this gives the same no-gap / no-overlap guarantee over topics.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

from cdpr_msgs.msg import CableForces
from rclpy.node import Node
from std_msgs.msg import String

from cdpr_ros.control.arbiter import Arbiter
from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, SETPOINT_QOS
from cdpr_ros.ros.conversions import stamp_to_ns
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

PARAMETERS = ParameterTable(
    Param("controllers", ["pid", "policy"],
          "controller names; each publishes on cdpr/<name>/cable_forces", read_only=True),
    Param("active_controller", "pid",
          "the controller whose commands reach the robot (runtime switch)"),
    Param("max_command_age", 0.5,
          "a controller that has not published for this long cannot be activated",
          unit="s", low=0.01, high=60.0),
)


class CommandArbiter(Node):
    """Wires an :class:`Arbiter` to the controllers' topics and the ``active_controller``."""

    def __init__(self) -> None:
        super().__init__("command_arbiter")
        values = PARAMETERS.declare(self)
        self.arbiter: Arbiter[CableForces] = Arbiter(values["controllers"],
                                                     values["active_controller"])
        self.pub = self.create_publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)
        self.active_pub = self.create_publisher(String, "cdpr/active_controller", SETPOINT_QOS)
        for name in self.arbiter.names:
            self.create_subscription(CableForces, f"cdpr/{name}/cable_forces",
                                     partial(self._on_command, name), COMMAND_QOS)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)
        self.active_pub.publish(String(data=self.arbiter.active))
        self.get_logger().info(
            f"controllers {self.arbiter.names}, active {self.arbiter.active!r}")

    @property
    def lockstep(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _on_command(self, name: str, msg: CableForces) -> None:
        out = self.arbiter.offer(name, msg, stamp_to_ns(msg.header.stamp), time.monotonic())
        if out is not None:
            self.pub.publish(out)

    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if "active_controller" in changes:
            return self.arbiter.refusal(changes["active_controller"], time.monotonic(),
                                        values["max_command_age"])
        return None

    def _apply(self, changes: dict[str, Any]) -> None:
        new = changes.get("active_controller")
        if new is None or new == self.arbiter.active:
            return
        old = self.arbiter.active
        out = self.arbiter.switch(new, self.lockstep)
        if out is not None:
            self.pub.publish(out)
        self.active_pub.publish(String(data=new))
        self.get_logger().info(f"active controller: {old!r} -> {new!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(CommandArbiter, args)


if __name__ == "__main__":
    raise SystemExit(main())
