"""Base of the controller nodes: state and setpoint in, stamped cable forces out.

``trigger: timer`` (real time): a timer at ``control_rate`` arms the controller and the next
state to arrive is used at once, so each command is computed from a state one transport
latency old rather than up to one state period old; a state not used yet that arrived at most
1 ms (half a period at most) before the tick is used at the tick
(:class:`~cdpr_ros.control.tick_trigger.TickTrigger`). ``trigger: state`` (lockstep): one command
per new state stamp, computed as soon as the setpoint of that same stamp is there, so a
lockstep run is deterministic (setpoints are kept by stamp, so a source that runs ahead of the
sim, e.g. a bag_player replaying recorded setpoints, is paired right too). Either way the
command carries the stamp of the state it was computed from. What the controller aims at is
:class:`~cdpr_ros.reference.setpoints.SetpointTracker`'s, the pairing
:class:`~cdpr_ros.reference.setpoints.StampPairing`'s.

Diagnostics: each cycle (compute and publish) is timed with ``time.perf_counter`` and its start
(``time.monotonic``) recorded in a :class:`~cdpr_ros.control.loop_stats.LoopStats`; a steady
1 Hz timer publishes ``/diagnostics`` (status ``cdpr/<node name>``, level by
:func:`~cdpr_ros.control.loop_stats.loop_level` over the last :data:`DIAGNOSTICS_WINDOW` s:
WARN on a low rate, a compute time p99 over half the period or missed periods, STALE when
nothing was computed, e.g. no state comes). All figures are in wall time. In lockstep the sim's
clock drives the loop (one cycle per state step, as fast as the graph goes), so
``achieved_rate_hz`` is steps per wall second, not judged, and no missed periods are counted.
"""

from __future__ import annotations

import time
from abc import abstractmethod
from typing import Any

import numpy as np
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from cdpr_ros.control.base import Controller, State
from cdpr_ros.control.loop_stats import LoopStats, loop_level
from cdpr_ros.control.tick_trigger import TickTrigger, fresh_window
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.reference.setpoints import (
    PAIRING_CAPACITY,
    SetpointTracker,
    StampedSetpoint,
    StampPairing,
)
from cdpr_ros.ros.contract import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    SETPOINT_QOS,
    SETPOINT_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.raw_cdr import (
    RawCableForces,
    RawSetpoint,
    RejectCounter,
    decode_setpoint,
    decode_state,
    encode_cable_forces,
    split_stamp,
)
from cdpr_ros.ros.scheduling import SCHEDULING

PARAMETERS = ParameterTable(
    Param("robot", "cdpr4", "robot description name or YAML path", read_only=True),
    Param("control_rate", 10.0, "control rate (runtime changeable)", unit="Hz",
          low=0.5, high=1000.0),
    Param("trigger", "timer",
          "timer: compute at control_rate from the newest inputs; state: once per new state "
          "stamp with the setpoint of that stamp (lockstep)", choices=("timer", "state"),
          read_only=True),
    Param("output_topic", COMMAND_TOPIC,
          "where commands go (cdpr/<name>/cable_forces behind a command_arbiter)",
          read_only=True),
) + SCHEDULING
"""The parameters every controller node has; a subclass adds its own and ``controller_name``
(whose default is the subclass's)."""


DIAGNOSTICS_WINDOW = 2.0
"""s: the loop's diagnostics report this recent window."""


def controller_name_param(default: str, note: str = "") -> Param:
    """The ``controller_name`` parameter with a subclass's default."""
    text = "name written into each command's controller field"
    return Param("controller_name", default, f"{text} ({note})" if note else text)


def setpoint_of(msg: RawSetpoint) -> StampedSetpoint:
    return StampedSetpoint(msg.stamp_ns, msg.position.copy(), msg.velocity.copy(),
                           msg.acceleration.copy(), msg.final)


Measured = tuple[int, str, State]
"""What a controller node takes of a state message: its stamp (ns), frame and the core's
state."""


class ControllerNode(Node):
    """Runs a :class:`Controller` in the loop; subclasses build the controller.

    A subclass passes its table (``PARAMETERS + ...``), builds its controller from
    :attr:`values` and calls :meth:`start`; it may override :meth:`start_error`,
    :meth:`change_error` and :meth:`apply_parameters`, and take its state from another topic
    (:meth:`subscribe_state`, :meth:`measure`: the box controller reads ``cdpr/odometry``).

    The loop's own messages take the raw path (:mod:`cdpr_ros.ros.raw_cdr`): the state and the
    setpoint arrive as CDR bytes and are decoded straight into numbers, and the command goes
    out as bytes, with no rclpy message objects; malformed bytes are counted by reason
    (diagnostics ``malformed_inputs``) and dropped.
    """

    def __init__(self, node_name: str, parameters: ParameterTable, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.parameters = parameters
        self.values = parameters.declare(self, validate=lambda _, v: self.start_error(v))
        try:
            self.robot: RobotDescription = load_robot(self.values["robot"])
        except (OSError, ValueError) as exc:
            raise ValueError(f"robot: {exc}") from exc
        self.lockstep = self.values["trigger"] == "state"
        self.controller_name: str = self.values["controller_name"]
        self.dt = 1.0 / self.values["control_rate"]  # control period, s
        self.state: Measured | None = None  # the newest state: stamp, frame, core state
        self.malformed = RejectCounter()  # inputs whose bytes were no message, by reason
        self.tracker = SetpointTracker()
        self.pairing = StampPairing()
        self.tick_trigger = TickTrigger(fresh_window(self.dt))
        self.pub = self.create_publisher(CableForces, self.values["output_topic"], COMMAND_QOS)
        self.state_sub = self.subscribe_state()
        setpoint_qos = SETPOINT_QOS
        if self.lockstep:  # a burst of setpoints ahead of the sim: none dropped
            setpoint_qos = QoSProfile(depth=PAIRING_CAPACITY, history=SETPOINT_QOS.history,
                                      reliability=SETPOINT_QOS.reliability,
                                      durability=SETPOINT_QOS.durability)
        self.setpoint_sub = self.create_subscription(TrajectorySetpoint, SETPOINT_TOPIC,
                                                     self._on_setpoint, setpoint_qos, raw=True)
        self.timer: Timer | None = None
        self.loop = LoopStats(self.dt, DIAGNOSTICS_WINDOW, count_missed=not self.lockstep)
        self._state_at: float | None = None  # monotonic s of the last state
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def start(self) -> None:
        """Call at the end of the subclass constructor: starts the loop, the diagnostics and
        the parameter checks."""
        if not self.lockstep:
            self.timer = self.create_timer(self.dt, self._on_timer)
        # steady: 1 Hz of wall time in lockstep too, and while no state (no /clock) comes
        self.create_timer(1.0, self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.parameters.bind(self, validate=self.change_error, apply=self._apply)

    # ----------------------------------------------------------------- subclass API
    @property
    @abstractmethod
    def controller(self) -> Controller: ...

    def start_error(self, values: dict[str, Any]) -> str | None:
        """Reason the start-up ``values`` cannot be used, or None (choices are checked)."""
        return None

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        """Reason to reject ``changes`` (``values``: all, once they apply), or None."""
        return None

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        """Apply committed ``changes``; :attr:`values` already holds them."""

    def diagnostic_warnings(self) -> list[str]:
        """The subclass's reasons for a WARN now (e.g. a policy run off its trained rate)."""
        return []

    def diagnostic_values(self) -> dict[str, Any]:
        """The subclass's extra diagnostics values."""
        return {}

    def subscribe_state(self) -> Subscription:
        """The subscription the loop's state comes from: ``cdpr/state``, raw."""
        return self.create_subscription(EndEffectorState, STATE_TOPIC, self._on_state,
                                        STATE_QOS, raw=True)

    def measure(self, msg: Any) -> Measured:
        """Stamp, frame and what the controller reads of a state (position and velocity)
        (raises :class:`~cdpr_ros.ros.raw_cdr.RawMessageError` for malformed bytes)."""
        raw = decode_state(msg)
        return raw.stamp_ns, raw.frame_id, State(raw.position.copy(), raw.velocity.copy())

    # ------------------------------------------------------------------- parameters
    def _apply(self, changes: dict[str, Any]) -> None:
        self.values = self.parameters.values(self)
        if "control_rate" in changes:
            self.dt = 1.0 / float(self.values["control_rate"])
            if self.timer is not None:
                self.timer.timer_period_ns = int(round(1e9 / self.values["control_rate"]))
                self.timer.reset()
            self.loop.set_period(self.dt)
            self.tick_trigger.fresh = fresh_window(self.dt)
        if "controller_name" in changes:
            self.controller_name = str(self.values["controller_name"])
        self.apply_parameters(changes)

    # ------------------------------------------------------------------------ inputs
    def _on_state(self, msg: Any) -> None:
        measured = self.malformed.decode(self.measure, msg)
        if measured is None:
            self._warn_malformed("state")
            return
        core = measured[2]
        if not all(np.all(np.isfinite(x)) for x in (
                core.position, core.velocity, core.orientation, core.angular_velocity)
                if x is not None):
            self.get_logger().warning("ignoring a state with non-finite values",
                                      throttle_duration_sec=1.0)
            return
        self.state = measured
        self._state_at = time.monotonic()
        self.tracker.observe(core.position)
        if self.lockstep:
            self._try_lockstep()
        elif self.tick_trigger.state(self._state_at):
            self._compute_and_publish()

    def _on_setpoint(self, data: bytes) -> None:
        raw = self.malformed.decode(decode_setpoint, data)
        if raw is None:
            self._warn_malformed("setpoint")
            return
        setpoint = setpoint_of(raw)
        if not setpoint.finite:
            self.get_logger().warning("ignoring a setpoint with non-finite values",
                                      throttle_duration_sec=1.0)
            return
        self.tracker.receive(setpoint)
        if self.lockstep:
            self.pairing.add(setpoint)
            self._try_lockstep()

    def _try_lockstep(self) -> None:
        stamp = None if self.state is None else self.state[0]
        setpoint = self.pairing.pair(stamp)
        if setpoint is not None:
            self.tracker.receive(setpoint)
            self._compute_and_publish()

    def _on_timer(self) -> None:
        if self.tick_trigger.tick(time.monotonic()):
            self._compute_and_publish()

    # ---------------------------------------------------------------------- control
    def _compute_and_publish(self) -> None:
        start, began = time.monotonic(), time.perf_counter()
        self._publish_command()
        self.loop.record(start, time.perf_counter() - began)

    def _publish_command(self) -> None:
        assert self.state is not None
        stamp, frame_id, state = self.state
        setpoint = self.tracker.current(stamp)
        tensions = self.controller.compute(state, setpoint, self.dt)
        self.pub.publish(encode_cable_forces(RawCableForces(
            *split_stamp(stamp), frame_id, np.asarray(tensions, dtype=np.float64),
            self.controller_name)))

    def _warn_malformed(self, what: str) -> None:
        last = self.malformed.last
        self.get_logger().warning(f"ignoring a malformed {what}: {last}",
                                  throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        """The loop over the recent window on ``/diagnostics`` (times in wall time)."""
        now = time.monotonic()
        report = self.loop.report(now)
        age = None if self._state_at is None else now - self._state_at
        if age is None:
            idle = "no state yet"
        elif age > 2.0 * self.dt:  # nothing computed and no state lately: say so (with the
            # timer trigger the last state can be one that came too early for its tick)
            idle = f"no state for {age:.1f} s"
        else:
            idle = "no setpoint for the state's stamp" if self.lockstep else ""
        level, message = loop_level(report, self.diagnostic_warnings(), idle)
        state_age = "none" if age is None else f"{age:.3f}"
        values: dict[str, Any] = {
            "achieved_rate_hz": f"{report.achieved_rate:.3f}",
            "nominal_rate_hz": f"{report.nominal_rate:g}",
            "compute_p50_ms": f"{report.compute_p50 * 1e3:.3f}",
            "compute_p99_ms": f"{report.compute_p99 * 1e3:.3f}",
            "compute_max_ms": f"{report.compute_max * 1e3:.3f}",
            "missed_periods": report.missed_periods if report.count_missed else "not counted",
            "recent_missed_periods": (report.recent_missed_periods if report.count_missed
                                      else "not counted"),
            "cycles": report.cycles,
            "recent_cycles": report.recent_cycles,
            "window_s": f"{report.window:g}",
            "trigger": self.values["trigger"],
            "controller_name": self.controller_name,
            "last_state_age_s": state_age,
            # this node's own view of the graph: 0 means it has not discovered a source yet
            # (it then holds where the robot was), whatever other nodes already see
            "state_publishers": self.count_publishers(self.state_sub.topic_name),
            "setpoint_publishers": self.count_publishers(self.setpoint_sub.topic_name),
            "malformed_inputs": sum(self.malformed.values()),
            **self.diagnostic_values(),
        }
        status = DiagnosticStatus(level=bytes([int(level)]), name=f"cdpr/{self.get_name()}",
                                  message=message, hardware_id=self.robot.name)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
