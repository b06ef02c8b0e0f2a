"""The robot's command boundary, one implementation for ``sim_node`` and ``servo_driver``.

Whatever stands for the robot (the simulator, or the driver of the real servo bus) takes cable
tension commands on ``cdpr/cable_forces`` and holds the load safe the same way, so a controller
cannot tell them apart. :class:`RobotBoundary` wires the ROS side of
:class:`~cdpr_ros.safety.supervisor.SafetySupervisor` into the robot's node: the safety
parameters (:data:`PARAMETERS`), the command reader, the e-stop topic and services, the hold
(the robot's own brake), one log line per safety event and ``/diagnostics``. The robot node
supplies what only it knows: how to brake, what to do with an accepted command, where the end
effector is, and its own counts for diagnostics.

With ``command_timeout`` and ``expected_command_period`` both 0 (the defaults) the watchdog's
timeout is learned from the stamps of the valid commands (:mod:`cdpr_ros.safety.command_period`
says what does and does not trip it): 2.5 learned periods, 0.5 s until learned; a change of a
controller's ``control_rate`` or the arbiter's ``active_controller`` on ``/parameter_events``
makes it relearn. ``/diagnostics`` carries the learned ``command_period``, the
``command_timeout`` in effect and where it comes from (``command_timeout_source``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from cdpr_msgs.msg import CableForces
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_parameter_events
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from cdpr_ros.model.robot import RobotDescription
from cdpr_ros.ros.contract import COMMAND_QOS, COMMAND_TOPIC, ESTOP_QOS, ESTOP_TOPIC
from cdpr_ros.ros.message_info import with_message_info
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.raw_cdr import RawCableForces, RawMessageError, decode_cable_forces
from cdpr_ros.safety.acceptance import AcceptanceConfig, CommandAcceptance
from cdpr_ros.safety.command_period import (
    AUTO_TIMEOUT_PERIODS,
    AUTO_TIMEOUT_S,
    MIN_GAPS,
    MIN_TIMEOUT_S,
    RATE_PARAMETERS,
    WINDOW,
    CommandPeriod,
)
from cdpr_ros.safety.command_sequence import CommandSequence
from cdpr_ros.safety.status import RecentWindow, level_of
from cdpr_ros.safety.supervisor import SafetySupervisor
from cdpr_ros.safety.watchdog import Watchdog
from cdpr_ros.safety.workspace import WorkspaceGuard

# The robot's command reader keeps more than the topic's keep-last 10: a flood from another
# publisher (thousands a second, rejected at ~10 us each) must not push the real controller's
# commands out of the queue before they are taken (the watchdog then held the robot).
COMMAND_READER_QOS = QoSProfile(depth=500, history=COMMAND_QOS.history,
                                reliability=COMMAND_QOS.reliability,
                                durability=COMMAND_QOS.durability)

PARAMETERS = ParameterTable(
    Param("expected_command_period", 0.0,
          "real time: count a gap when commands are further apart than 1.5 x this, and the "
          "watchdog's period (0 = off: no gaps counted, the period learned)",
          unit="s", low=0.0, high=10.0),
    Param("watchdog", True, "real time: hold (brakes) when no valid command came for "
          "command_timeout (lockstep waits by design: no watchdog)"),
    Param("command_timeout", 0.0,
          f"watchdog timeout; 0 = auto: {AUTO_TIMEOUT_PERIODS} x expected_command_period, or "
          f"if that is 0 {AUTO_TIMEOUT_PERIODS} x the period learned from the valid commands' "
          f"stamps (median of the last {WINDOW} gaps, clamped to {MIN_TIMEOUT_S}.."
          f"{AUTO_TIMEOUT_S} s; {AUTO_TIMEOUT_S} s before {MIN_GAPS} gaps and after a "
          "control_rate or active_controller change on any node)", unit="s", low=0.0,
          high=60.0),
    Param("resume_commands", 3, "leave a watchdog hold after this many consecutive valid "
          "commands, each within command_timeout of the previous", low=1, high=1000),
    Param("max_command_age", 0.5, "real time: reject a command stamped longer ago than this "
          "(receiving clock; 0 = off)", unit="s", low=0.0, high=60.0),
    Param("future_tolerance", 0.05, "real time: reject a command stamped further ahead than "
          "this", unit="s", low=0.0, high=60.0),
    Param("clip_tolerance", 0.01, "clip tensions at most this far outside the limits (a "
          "controller's own clip, rounded); reject beyond", unit="N", low=0.0, high=100.0),
    Param("tension_rate_limit", 0.0, "bound each tension's change per second of stamp "
          "(0 = off)", unit="N/s", low=0.0, high=1.0e6),
    Param("workspace_margin", 0.1, "hold when the end effector leaves the workspace box grown "
          "by this (the frame and floor)", unit="m", low=0.0, high=1.0, read_only=True),
    Param("diagnostics_window", 2.0, "diagnostics report what happened within this window",
          unit="s", low=0.1, high=60.0),
)
"""The safety parameters every robot node has (the robot node adds its own)."""


def command_timeout(values: dict[str, Any], lockstep: bool = False,
                    learned: CommandPeriod | None = None) -> tuple[float, str]:
    """The watchdog timeout in effect (0 = off) and where it comes from: lockstep or
    ``watchdog`` false: off; else ``command_timeout``, ``expected_command_period``, the
    ``learned`` period, or the fallback (none learned yet)."""
    if lockstep or not values["watchdog"]:
        return 0.0, "off"
    if values["command_timeout"] > 0:
        return float(values["command_timeout"]), "command_timeout"
    period = values["expected_command_period"]
    if period > 0:
        return AUTO_TIMEOUT_PERIODS * period, "expected_command_period"
    if learned is None or learned.period is None:
        return AUTO_TIMEOUT_S, "fallback"
    return learned.timeout, "learned"


class Brakes(Protocol):
    """The robot's hold: cable lengths locked (the sim: the end effector stopped where it is,
    or at ``at``)."""

    @property
    def braked(self) -> bool: ...

    def brake(self, at: np.ndarray | None = None) -> None: ...


Accepted = Callable[[np.ndarray, RawCableForces, int], None]
"""What the robot does with a command that passed: (tensions N, the message, receive time ns)."""


class RobotBoundary:
    """Commands in through the safety supervisor, holds out through ``brakes``, diagnostics.

    ``expected_stamp`` (lockstep) gives the stamp a command must carry (the step's); None in
    real time; ``before_command`` is called before each command is handled (a state loop that
    is due runs first). Call :meth:`tick` from the robot's state loop, :meth:`guard` with each new
    end-effector position, :meth:`apply_parameters` from the node's post-set callback.
    """

    def __init__(self, node: Node, robot: RobotDescription, values: dict[str, Any],
                 brakes: Brakes, on_accepted: Accepted, *, status_name: str,
                 lockstep: bool = False,
                 expected_stamp: Callable[[], int | None] | None = None,
                 extra_counts: Callable[[], dict[str, int]] | None = None,
                 extra_values: Callable[[], dict[str, Any]] | None = None,
                 before_command: Callable[[], None] | None = None) -> None:
        self.node = node
        self.robot = robot
        self.values = {k: values[k] for k in PARAMETERS.params}
        self.brakes = brakes
        self.on_accepted = on_accepted
        self.status_name = status_name
        self.lockstep = lockstep
        self.expected_stamp = expected_stamp or (lambda: None)
        self.extra_counts = extra_counts or dict
        self.extra_values = extra_values or dict
        self.before_command = before_command
        self.faults_extra: list[str] = []  # the robot's own faults (bus, calibration)
        self.period = CommandPeriod()
        timeout, self.timeout_source = command_timeout(values, lockstep, self.period)
        self.safety = SafetySupervisor(
            CommandAcceptance(AcceptanceConfig(
                robot.n_cables, robot.tension_min, robot.tension_max,
                values["clip_tolerance"], values["max_command_age"],
                values["future_tolerance"], values["tension_rate_limit"])),
            Watchdog(timeout, values["resume_commands"]),
            WorkspaceGuard(robot.workspace, values["workspace_margin"]))
        self.window = RecentWindow(values["diagnostics_window"])
        self.last_controller = ""
        self._last_log = -1e9
        self._last_diag = -1e9
        self.diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.sequence = CommandSequence()  # commands missing / repeated on the way here
        # raw: the command's bytes decoded here (cdpr_ros.ros.raw_cdr), no message object
        self.command_sub = node.create_subscription(
            CableForces, COMMAND_TOPIC, with_message_info(self._on_command), COMMAND_READER_QOS,
            raw=True)
        self.estop_sub = node.create_subscription(Bool, ESTOP_TOPIC, self._on_estop_topic,
                                                  ESTOP_QOS)
        self.services = [node.create_service(Trigger, "~/estop", self._on_estop_service),
                         node.create_service(Trigger, "~/reset_estop", self._on_reset_estop)]
        # a controller's rate changed or the arbiter switched: the period may change (lockstep
        # has no watchdog)
        self.events_sub = None if lockstep else node.create_subscription(
            ParameterEvent, "/parameter_events", self._on_parameter_event,
            qos_profile_parameter_events)

    def destroy(self) -> None:
        """Remove the reader, e-stop topic and services and the diagnostics publisher."""
        self.node.destroy_subscription(self.command_sub)
        self.node.destroy_subscription(self.estop_sub)
        if self.events_sub is not None:
            self.node.destroy_subscription(self.events_sub)
        for service in self.services:
            self.node.destroy_service(service)
        self.node.destroy_publisher(self.diag_pub)

    # -------------------------------------------------------------------- parameters
    def apply_parameters(self, changes: dict[str, Any]) -> None:
        """Apply committed changes of :data:`PARAMETERS` (others are ignored)."""
        self.values.update({k: v for k, v in changes.items() if k in PARAMETERS.params})
        values = self.values
        self._update_timeout()
        self.safety.watchdog.resume_after = values["resume_commands"]
        config = self.safety.acceptance.config
        config.clip_tolerance = values["clip_tolerance"]
        config.max_command_age = values["max_command_age"]
        config.future_tolerance = values["future_tolerance"]
        config.rate_limit = values["tension_rate_limit"]
        if "diagnostics_window" in changes:
            self.window = RecentWindow(changes["diagnostics_window"])

    def _update_timeout(self) -> None:
        timeout, self.timeout_source = command_timeout(self.values, self.lockstep, self.period)
        self.safety.watchdog.timeout = timeout

    def describe_timeout(self) -> str:
        """The watchdog timeout in effect, in words (for a log line)."""
        timeout = self.safety.watchdog.timeout
        if self.timeout_source == "off":
            return "off"
        if self.timeout_source == "fallback":
            return f"{timeout} s until the command period is learned"
        return f"{timeout:.3f} s ({self.timeout_source})"

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """Another node's control_rate or active_controller changed: relearn the period."""
        if event.node == self.node.get_fully_qualified_name():
            return
        names = sorted({p.name for p in event.changed_parameters} & RATE_PARAMETERS)
        if not names:
            return
        self.period.forget()
        was = self.timeout_source
        self._update_timeout()
        if was == "learned":
            self.node.get_logger().info(
                f"{', '.join(names)} changed on {event.node}: relearning the command period "
                f"(watchdog {self.safety.watchdog.timeout} s until then)")

    # ----------------------------------------------------------------------- commands
    def _on_command(self, data: bytes, info: dict[str, int]) -> None:
        """Cheap for a rejected command: no allocation beyond the checks, throttled logging.
        ``before_command`` runs first: the robot's state loop, if it is due, so a flood of
        commands queued ahead of its timer cannot starve it. Every command, valid or not, is
        counted by its publisher's sequence number (``info``: the rmw message info); bytes that
        are no CableForces are rejected as ``malformed`` (the reason logged)."""
        self.sequence.observe(info["publication_sequence_number"], info["source_timestamp"],
                              self._command_publishers)
        if self.before_command is not None:
            self.before_command()
        try:
            msg = decode_cable_forces(data)
        except RawMessageError as exc:
            why = str(exc)
            self.safety.on_malformed()
            self.report_events()
            self.throttled(lambda: f"rejected a malformed command: {why} "
                           f"({self.safety.acceptance.counts.rejected_total} rejected in all)")
            return
        now, stamp = self.node.get_clock().now().nanoseconds, msg.stamp_ns
        tensions = self.safety.on_command(msg.tensions, stamp, now, time.monotonic(),
                                          self.expected_stamp())
        if self.safety.last_reason is None:  # valid (applied or held): its stamp counts
            self.period.observe(stamp * 1e-9)
            if self.timeout_source in ("learned", "fallback"):
                self._update_timeout()
        self.report_events()
        if tensions is None:
            reason = self.safety.last_reason
            if reason is not None:
                counts = self.safety.acceptance.counts
                self.throttled(lambda: f"rejected command from {msg.controller!r}: "
                               f"{reason.value} ({counts.rejected[reason]} so, "
                               f"{counts.rejected_total} in all)")
            return
        self.last_controller = msg.controller
        if self.faults_extra:  # valid (the watchdog saw it) but the robot holds for a fault
            return
        self.on_accepted(tensions, msg, now)

    def throttled(self, text: Callable[[], str]) -> None:
        """One warning a second at most; ``text`` is only formatted when it is logged."""
        mono = time.monotonic()
        if mono - self._last_log >= 1.0:
            self._last_log = mono
            self.node.get_logger().warning(text())

    def report_events(self) -> None:
        """Each safety event: one log line (ERROR for a hold), the brake, diagnostics at once."""
        events = self.safety.take_events()
        for hold, event in events:
            if hold:
                self.node.get_logger().error(event)
            else:
                self.node.get_logger().info(event)
        if events:
            if self.safety.holding:
                self.brakes.brake()
            self.publish_diagnostics()

    def guard(self, position: np.ndarray) -> None:
        """Hold (at the box's edge) if ``position`` left the guarded workspace."""
        stop = self.safety.check_position(position)
        if stop is not None:
            self.brakes.brake(at=stop)
            self.report_events()

    def tick(self) -> bool:
        """The watchdog's check (True: it tripped now; the caller brings its plant up to now,
        then calls :meth:`report_events`) ."""
        return self.safety.tick(time.monotonic())

    def fault(self, text: str) -> bool:
        """A fault of the robot itself (bus, drive): hold, one log line, diagnostics at once;
        the same fault again while it stands does nothing. True if it is new."""
        if text in self.faults_extra:
            return False
        self.faults_extra.append(text)
        self.node.get_logger().error(f"{text}: holding")
        self.brakes.brake()
        self.publish_diagnostics()
        return True

    def clear_faults(self) -> None:
        if self.faults_extra:
            self.node.get_logger().info(f"cleared: {'; '.join(self.faults_extra)}")
            self.faults_extra = []

    @property
    def holding(self) -> bool:
        return self.safety.holding or bool(self.faults_extra)

    # -------------------------------------------------------------------------- e-stop
    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.safety.trigger_estop(f"{ESTOP_TOPIC} true")
            self.report_events()

    def _on_estop_service(self, request: Trigger.Request,
                          response: Trigger.Response) -> Trigger.Response:
        new = self.safety.trigger_estop("~/estop service")
        self.report_events()
        response.success = True
        response.message = "e-stop latched" if new else "e-stop already latched"
        return response

    def _on_reset_estop(self, request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        cleared = self.safety.reset_faults()
        if self.faults_extra:  # the robot's own: they come back at once if still there
            cleared = "; ".join(self.faults_extra) + (
                "" if cleared == "nothing latched" else f", {cleared}")
            self.clear_faults()
        response.message = f"cleared: {cleared}"
        self.report_events()
        response.success = True
        return response

    def _command_publishers(self) -> int:
        return self.node.count_publishers(COMMAND_TOPIC)

    # --------------------------------------------------------------------- diagnostics
    def diagnostics_due(self) -> None:
        """1 Hz from the robot's tick: in lockstep a separate 1 s timer beside the 5 ms one fired
        only now and then under the EventsExecutor (2 in 6 s, measured on the code before)."""
        if time.monotonic() - self._last_diag >= 1.0:
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """The level now (safety.status's rule over ``diagnostics_window``), the holds and the
        cumulative counts, rejections by reason included."""
        mono = self._last_diag = time.monotonic()
        safety = self.safety
        publishers = self._command_publishers()
        self.sequence.publishers(publishers)
        seq = self.sequence.counts
        totals = dict(safety.counts(), **self.extra_counts(), commands_counted=seq.counted,
                      commands_uncounted=seq.uncounted, commands_missing=seq.missing,
                      commands_duplicated=seq.duplicates, command_restarts=seq.restarts)
        recent = self.window.update(mono, totals)
        level, message = level_of(self.faults_extra + safety.faults(mono), recent)
        age = safety.watchdog.age(mono)
        watchdog = ("off" if safety.watchdog.timeout <= 0 else "holding"
                    if safety.watchdog.holding else "armed" if safety.watchdog.armed
                    else "waiting for the first command")
        values: dict[str, Any] = dict(
            totals, holding=self.holding, braked=self.brakes.braked,
            estop=safety.estop.latched, workspace="fault" if safety.guard.tripped else "ok",
            watchdog=watchdog, command_timeout=round(safety.watchdog.timeout, 6),
            command_timeout_source=self.timeout_source,
            command_period="none" if self.period.period is None else round(self.period.period, 6),
            last_command_age="none" if age is None else f"{age:.3f}",
            controller=self.last_controller, command_publishers=publishers)
        values.update({f"recent_{k}": v for k, v in recent.items() if k in
                       ("commands", "rejected", "clipped", "rate_limited", "gaps")})
        values.update(self.extra_values())
        status = DiagnosticStatus(level=bytes([int(level)]), name=self.status_name,
                                  message=message, hardware_id=self.robot.name)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
