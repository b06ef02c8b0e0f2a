"""``command_arbiter``: forwards the active controller's commands to the robot, with failover.

Every controller in ``controllers`` runs all the time (hot standby, so the incoming one is warm)
and publishes on ``cdpr/<name>/cable_forces``; the arbiter forwards only the active one's
commands to ``cdpr/cable_forces``, by the rules of :class:`cdpr_ros.control.arbiter.Arbiter`.

* Setting ``active_controller`` switches at once: an unknown name, or a controller that is not
  fresh (silent for more than ``stale_periods`` of its own observed periods, or
  ``max_command_age``), is refused with the reason and the old controller stays. An accepted
  switch must be confirmed by the incoming controller's next command, else it is undone.
* A steady-clock timer (period ``max_command_age`` / 10, at least 5 ms) runs the failover rule:
  the active controller silent for ``max_command_age`` (once heard) -> the first fresh of
  ``fallback_controllers`` takes over; with none, nothing is forwarded (the robot's watchdog
  holds) until the active controller sends again or a fallback is fresh.
* ``active_controller`` always names the controller forwarded now: the node sets it itself on a
  failover or revert. While nothing is forwarded it keeps the last active name, and
  ``cdpr/active_controller`` carries ``""``; ``/diagnostics`` (``cdpr/command_arbiter``) says
  OK (forwarding the requested controller), WARN (forwarding another one, and why) or ERROR
  (nothing forwarded, and why), at 1 Hz and at once on every change, with one log line.

Compared with ros2_control's controller switch (deactivate the old, activate the new within
one update cycle) this gives the same no-gap / no-overlap guarantee over topics; its
``fallback_controllers`` are the model for the failover.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

from cdpr_msgs.msg import CableForces
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from std_msgs.msg import String

from cdpr_ros.control.arbiter import Arbiter, Change, Level
from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, SETPOINT_QOS
from cdpr_ros.ros.introspection import INTROSPECTION
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.raw_cdr import RejectCounter, decode_cable_forces
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING

PARAMETERS = ParameterTable(
    Param("controllers", ["pid", "policy"],
          "controller names; each publishes on cdpr/<name>/cable_forces", read_only=True),
    Param("active_controller", "pid",
          "the controller whose commands reach the robot (runtime switch; set by the node itself "
          "on a failover)"),
    Param("fallback_controllers", [],
          "in order: who takes over when the active controller is silent for max_command_age",
          array="string_array", read_only=True),
    Param("max_command_age", 0.5,
          "the active controller silent this long fails over; no controller older than this "
          "is fresh", unit="s", low=0.01, high=60.0),
    Param("stale_periods", 2.0,
          "a controller is fresh while its last command is at most this many of its own "
          "observed periods old (lockstep: stamp steps behind the robot)", low=1.0, high=100.0),
) + SCHEDULING + INTROSPECTION
DIAGNOSTIC_NAME = "cdpr/command_arbiter"
MIN_CHECK_PERIOD = 0.005  # s


def check_period(max_command_age: float) -> float:
    """The failover check's period: well under ``max_command_age``."""
    return max(MIN_CHECK_PERIOD, max_command_age / 10.0)


class CommandArbiter(Node):
    """Wires an :class:`Arbiter` to the controllers' topics, a timer and its reports."""

    def __init__(self) -> None:
        super().__init__("command_arbiter")
        values = PARAMETERS.declare(self)
        # raw: each command's bytes forwarded as they came (only the stamp is read)
        self.arbiter: Arbiter[bytes] = Arbiter(
            values["controllers"], values["active_controller"], values["fallback_controllers"],
            max_command_age=values["max_command_age"], stale_periods=values["stale_periods"],
            now=time.monotonic())
        self._own_update = False
        self.malformed = RejectCounter()  # commands whose bytes were no CableForces
        self.pub = self.create_publisher(CableForces, COMMAND_TOPIC, COMMAND_QOS)
        self.active_pub = self.create_publisher(String, "cdpr/active_controller", SETPOINT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        for name in self.arbiter.names:
            self.create_subscription(CableForces, f"cdpr/{name}/cable_forces",
                                     partial(self._on_command, name), COMMAND_QOS, raw=True)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)  # runs in lockstep too
        self.check_timer = self._make_check_timer()
        self.create_timer(1.0, self._publish_diagnostics, clock=self.steady)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)
        self._publish_active()
        self.get_logger().info(
            f"controllers {self.arbiter.names}, active {self.arbiter.active!r}, "
            f"fallbacks {self.arbiter.fallbacks}")

    @property
    def lockstep(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _make_check_timer(self) -> Timer:
        return self.create_timer(check_period(self.arbiter.max_command_age), self._check,
                                 clock=self.steady)

    def _on_command(self, name: str, data: bytes) -> None:
        command = self.malformed.decode(decode_cable_forces, data)
        if command is None:  # never forwarded: the robot would only reject it
            self.get_logger().warning(f"dropping a malformed command from {name!r}: "
                                      f"{self.malformed.last}", throttle_duration_sec=1.0)
            return
        before = self.arbiter.forwarding_to
        out = self.arbiter.offer(name, bytes(data), command.stamp_ns, time.monotonic())
        if out is not None:
            self.pub.publish(out)
        if self.arbiter.forwarding_to != before:
            self._report(Change("resume", name, name, self.arbiter.reason))

    def _check(self) -> None:
        change = self.arbiter.check(time.monotonic(), self.lockstep)
        if change is None:
            return
        if change.command is not None:
            self.pub.publish(change.command)
        if change.new is not None:
            self._set_active_parameter(change.new)
        self._report(change)

    def _set_active_parameter(self, name: str) -> None:
        """Make the parameter read back what is forwarded (past the switch validation)."""
        self._own_update = True
        try:
            result = self.set_parameters([Parameter("active_controller", value=name)])[0]
        finally:
            self._own_update = False
        self.malformed = RejectCounter()  # commands whose bytes were no CableForces
        if not result.successful:
            self.get_logger().error(f"could not set active_controller to {name!r}: "
                                    f"{result.reason}")

    def _report(self, change: Change[CableForces]) -> None:
        text = f"{change.kind}: {change.reason}"
        if change.new is None:
            self.get_logger().error(text)
        else:
            self.get_logger().warn(text)
        self._publish_active()
        self._publish_diagnostics()

    def _publish_active(self) -> None:
        self.active_pub.publish(String(data=self.arbiter.forwarding_to or ""))

    def _publish_diagnostics(self) -> None:
        level, message, values = self.arbiter.health(time.monotonic())
        byte = {Level.OK: DiagnosticStatus.OK, Level.WARN: DiagnosticStatus.WARN,
                Level.ERROR: DiagnosticStatus.ERROR}[level]
        status = DiagnosticStatus(level=byte, name=DIAGNOSTIC_NAME, message=message,
                                  hardware_id=self.get_name())
        values["malformed_commands"] = str(sum(self.malformed.values()))
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if self._own_update:
            return None
        if "active_controller" in changes:
            return self.arbiter.refusal(changes["active_controller"], time.monotonic(),
                                        self.lockstep)
        return None

    def _apply(self, changes: dict[str, Any]) -> None:
        if self._own_update:
            return
        if "stale_periods" in changes:
            self.arbiter.stale_periods = float(changes["stale_periods"])
        if "max_command_age" in changes:
            self.arbiter.max_command_age = float(changes["max_command_age"])
            self.destroy_timer(self.check_timer)
            self.check_timer = self._make_check_timer()
        new = changes.get("active_controller")
        if new is None:
            return
        old = self.arbiter.active
        out = self.arbiter.switch(new, time.monotonic())  # same name: acknowledged
        if out is not None:
            self.pub.publish(out)
        self._publish_active()
        self._publish_diagnostics()
        if new != old:
            self.get_logger().info(f"active controller: {old!r} -> {new!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(CommandArbiter, args)


if __name__ == "__main__":
    raise SystemExit(main())
