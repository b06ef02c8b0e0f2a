"""``command_arbiter``: forwards the active controller's commands to the robot.

Every controller in ``controllers`` runs all the time (hot standby, so the incoming one is warm)
and publishes on ``cdpr/<name>/cable_forces``; the arbiter forwards only the active one's
commands to ``cdpr/cable_forces``. Setting ``active_controller`` switches at the next command:

* an unknown name, or a controller that has not published within ``max_command_age``, is
  rejected with the reason, and the old controller stays;
* on an accepted switch the newest command of the incoming controller is forwarded at once
  if it is fresh (in lockstep: if it is for a state the robot has not been commanded for), so
  no control period goes without a command; after the switch nothing from the old controller
  is forwarded.

Compared with ros2_control's controller switch (deactivate the old, activate the new within
one update cycle) this gives the same no-gap / no-overlap guarantee over topics.
"""

from __future__ import annotations

import time

from cdpr_msgs.msg import CableForces
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, SETPOINT_QOS
from cdpr_ros.ros.conversions import stamp_to_ns
from cdpr_ros.ros.params import accepted, describe, rejected
from cdpr_ros.ros.runner import run_node


class CommandArbiter(Node):
    def __init__(self) -> None:
        super().__init__("command_arbiter")
        self.declare_parameter("controllers", ["pid", "policy"], describe(
            "controller names; each publishes on cdpr/<name>/cable_forces", read_only=True))
        self.declare_parameter("active_controller", "pid", describe(
            "the controller whose commands reach the robot (runtime switch)"))
        self.declare_parameter("max_command_age", 0.5, describe(
            "a controller that has not published for this long cannot be activated, s",
            low=0.01, high=60.0))
        self.names = list(self.get_parameter("controllers").value)
        if not self.names or len(set(self.names)) != len(self.names):
            raise ValueError(f"controllers must be distinct names, got {self.names}")
        self.active = self.get_parameter("active_controller").value
        if self.active not in self.names:
            raise ValueError(f"active_controller {self.active!r} is not in {self.names}")
        self.latest: dict[str, tuple[CableForces, float]] = {}
        self.forwarded_stamp = -1
        self.forwarded = 0
        self.switches: list[tuple[float, str, str]] = []
        self.pub = self.create_publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)
        self.active_pub = self.create_publisher(String, "cdpr/active_controller", SETPOINT_QOS)
        for name in self.names:
            self.create_subscription(CableForces, f"cdpr/{name}/cable_forces",
                                     lambda msg, n=name: self._on_command(n, msg), COMMAND_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.active_pub.publish(String(data=self.active))
        self.get_logger().info(f"controllers {self.names}, active {self.active!r}")

    @property
    def lockstep(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _forward(self, msg: CableForces) -> None:
        self.forwarded_stamp = stamp_to_ns(msg.header.stamp)
        self.forwarded += 1
        self.pub.publish(msg)

    def _on_command(self, name: str, msg: CableForces) -> None:
        self.latest[name] = (msg, time.monotonic())
        if name == self.active and stamp_to_ns(msg.header.stamp) > self.forwarded_stamp:
            self._forward(msg)

    def _on_set_parameters(self, params: list[Parameter]):
        for param in params:
            if param.name != "active_controller":
                continue
            new = param.value
            if new not in self.names:
                return rejected(f"unknown controller {new!r}; known: {', '.join(self.names)}")
            if new == self.active:
                continue
            age_limit = self.get_parameter("max_command_age").value
            last = self.latest.get(new)
            if last is None or time.monotonic() - last[1] > age_limit:
                return rejected(f"controller {new!r} has not published within {age_limit} s; "
                                f"is it running?")
            self._switch(new)
        return accepted()

    def _switch(self, new: str) -> None:
        old, self.active = self.active, new
        msg, _ = self.latest[new]
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp > self.forwarded_stamp:
            self._forward(msg)
        elif not self.lockstep:
            # Real time: the incoming controller's phase may lag; its newest command is fresh
            # (checked above), so it goes out now and its next ones follow.
            self._forward(msg)
        self.switches.append((time.monotonic(), old, new))
        self.active_pub.publish(String(data=new))
        self.get_logger().info(f"active controller: {old!r} -> {new!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(CommandArbiter, args)


if __name__ == "__main__":
    raise SystemExit(main())
