"""``sim_node``: the simulated robot. Cable tension commands in, end-effector state out.

Real-time mode: the plant is integrated up to the current time whenever a command arrives
(so each command acts from its arrival, zero-order hold) and on every state tick.
Lockstep mode: the node owns ``/clock``; it advances exactly one ``control_period`` when the
command computed from the current state (same stamp) has arrived, or when ``lockstep_timeout``
of wall time passes (the held command is then reused and a gap counted). The rules are
:mod:`cdpr_ros.model.simulator`'s; this node wires them to topics, timers and parameters.

Safety (:mod:`cdpr_ros.safety`, the same classes a hardware driver uses): every command passes
the acceptance checks (length, stamp age / future / order, or the lockstep step's stamp, finite,
range with a clip tolerance, optional rate limit); the watchdog holds (brakes) after
``command_timeout`` without a valid command and resumes after ``resume_commands`` consecutive
fresh ones (real time only: in lockstep the sim waits for commands by design); the e-stop
(``cdpr/estop`` true, or ``~/estop``) latches a hold until ``~/reset_estop``; the end effector
stops and holds at the workspace box + ``workspace_margin`` (frame and floor). Every hold is
one log line and a /diagnostics ERROR at once.

A hardware driver that replaces this node must provide the same contract: subscribe to
``cdpr/cable_forces`` (cdpr_msgs/CableForces, N), publish ``cdpr/state``
(cdpr_msgs/EndEffectorState) at a steady rate with the sampling time in the stamp.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import CableForces, EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cdpr_ros.model.dynamics import INTEGRATION_MODES, Plant, Realism
from cdpr_ros.model.kinematics import cable_lengths
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.simulator import LockstepStepper, RealTimeStepper, Tick
from cdpr_ros.ros.contract import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    ESTOP_QOS,
    ESTOP_TOPIC,
    MARKER_QOS,
    MARKERS_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector, period_of
from cdpr_ros.ros.runner import run_node
from cdpr_ros.safety.acceptance import AcceptanceConfig, CommandAcceptance
from cdpr_ros.safety.status import RecentWindow, level_of
from cdpr_ros.safety.supervisor import SafetySupervisor
from cdpr_ros.safety.watchdog import Watchdog
from cdpr_ros.safety.workspace import WorkspaceGuard
from sim_node.markers import markers

AUTO_TIMEOUT_PERIODS = 2.5
"""command_timeout 0 (auto): this many expected command periods (hold within 3 periods)."""
AUTO_TIMEOUT_S = 0.5
"""command_timeout 0 (auto) with no expected_command_period."""

# The robot's command reader keeps more than the topic's keep-last 10: a flood from another
# publisher (thousands a second, rejected at ~10 us each) must not push the real controller's
# commands out of the queue before they are taken (the watchdog then held the robot).
COMMAND_READER_QOS = QoSProfile(depth=500, history=COMMAND_QOS.history,
                                reliability=COMMAND_QOS.reliability,
                                durability=COMMAND_QOS.durability)

PARAMETERS = ParameterTable(
    Param("robot", "cdpr4",
          "robot description: a name in config/ (cdpr4, cdpr8) or a YAML path", read_only=True),
    Param("frame_id", "world", "frame of the state", read_only=True),
    Param("initial_position", [0.0, 0.0, 1.0],
          "start (and reset) position of the end effector", unit="m"),
    Param("integration_mode", "fine",
          "fine (velocity-Verlet sub-steps at physics_rate) or paper (Euler at the period; "
          "step-exact with the paper only in lockstep)", choices=INTEGRATION_MODES,
          read_only=True),
    Param("physics_rate", 1000.0, "sub-step rate of the fine integrator", unit="Hz",
          low=10.0, high=100000.0),
    Param("state_rate", 100.0, "state publication rate in real time", unit="Hz",
          low=1.0, high=2000.0),
    Param("marker_rate", 10.0, "RViz marker rate (0 = off)", unit="Hz", low=0.0, high=60.0),
    Param("lockstep", False, "advance one control_period per received command, publishing "
          "/clock", read_only=True),
    Param("control_period", 0.1, "lockstep step", unit="s", low=0.001, high=2.0),
    Param("lockstep_timeout", 1.0,
          "lockstep: wall time to wait for a command before stepping with the held one",
          unit="s", low=0.001, high=60.0),
    Param("hold_until_first_command", True,
          "keep the end effector still (drives braked) until the first valid command",
          read_only=True),
    Param("expected_command_period", 0.0,
          "real time: count a gap when commands are further apart than 1.5 x this (0 = off)",
          unit="s", low=0.0, high=10.0),
    Param("watchdog", True, "real time: hold (brakes) when no valid command came for "
          "command_timeout (lockstep waits by design: no watchdog)"),
    Param("command_timeout", 0.0,
          f"watchdog timeout; 0 = auto: {AUTO_TIMEOUT_PERIODS} x expected_command_period, or "
          f"{AUTO_TIMEOUT_S} s if that is 0", unit="s", low=0.0, high=60.0),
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
    Param("sensor_noise", 0.0, "position noise std", unit="m", low=0.0, high=0.1),
    Param("actuation_noise", 0.0, "tension noise std", unit="N", low=0.0, high=10.0),
    Param("mass_error", 0.0, "true mass / model mass - 1", low=-0.9, high=10.0,
          read_only=True),
)


def _step_ns(period: float) -> int:
    return int(round(period * 1e9))


class SimNode(Node):
    """Point-mass CDPR simulator: a :class:`Plant` stepped in real time or in lockstep."""

    def __init__(self) -> None:
        super().__init__("sim_node")
        values = PARAMETERS.declare(self)
        self.robot = load_robot(values["robot"])
        reason = self._validate(values, values)
        if reason:
            raise ValueError(reason)
        self.frame_id = values["frame_id"]
        self.initial = np.asarray(values["initial_position"], dtype=np.float64)
        self.plant = Plant(
            self.robot, 1, values["integration_mode"], 1.0 / values["physics_rate"],
            Realism(mass_error=values["mass_error"], sensor_noise=values["sensor_noise"],
                    actuation_noise=values["actuation_noise"]))
        self.plant.reset(self.initial[None])
        self.last_controller = ""

        self.state_pub = self.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKER_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.values = values
        self.safety = SafetySupervisor(
            CommandAcceptance(AcceptanceConfig(
                self.robot.n_cables, self.robot.tension_min, self.robot.tension_max,
                values["clip_tolerance"], values["max_command_age"],
                values["future_tolerance"], values["tension_rate_limit"])),
            Watchdog(self._command_timeout(values), values["resume_commands"]),
            WorkspaceGuard(self.robot.workspace, values["workspace_margin"]))
        self.window = RecentWindow(values["diagnostics_window"])
        self._last_log = -1e9
        self.create_subscription(CableForces, COMMAND_TOPIC, self._on_command,
                                 COMMAND_READER_QOS)
        self.create_subscription(Bool, ESTOP_TOPIC, self._on_estop_topic, ESTOP_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/estop", self._on_estop_service)
        self.create_service(Trigger, "~/reset_estop", self._on_reset_estop)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)

        self._marker_timer: Timer | None = None
        self._set_marker_rate(values["marker_rate"])
        self._last_diag = -1e9  # published from the ticks (1 Hz) and at once on events
        self.stepper: LockstepStepper | RealTimeStepper
        if values["lockstep"]:
            self.clock_pub = self.create_publisher(Clock, "/clock", 10)
            self.stepper = LockstepStepper(self.plant, _step_ns(values["control_period"]),
                                           values["lockstep_timeout"], time.monotonic())
            self._publish_step(self.stepper.sim_ns)
            self.create_timer(0.005, self._lockstep_tick)
            how = f"lockstep at {values['control_period']} s"
        else:
            self.stepper = RealTimeStepper(
                self.plant, self.get_clock().now().nanoseconds,
                values["hold_until_first_command"], values["expected_command_period"])
            self._state_timer = self.create_timer(period_of(values["state_rate"]),
                                                  self._realtime_tick)
            how = f"real time, watchdog {self.safety.watchdog.timeout} s"
        self.get_logger().info(f"{self.robot.name}: {self.robot.n_cables} cables, "
                               f"{values['integration_mode']} physics, {how}")

    def _command_timeout(self, values: dict[str, Any]) -> float:
        """The watchdog timeout in effect (0 = off): lockstep or ``watchdog`` false: off."""
        if values["lockstep"] or not values["watchdog"]:
            return 0.0
        if values["command_timeout"] > 0:
            return float(values["command_timeout"])
        period = values["expected_command_period"]
        return AUTO_TIMEOUT_PERIODS * period if period > 0 else AUTO_TIMEOUT_S

    # -------------------------------------------------------------------- parameters
    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        """Types, ranges (NaN included) and choices are the table's; the start must be inside."""
        if "initial_position" in changes:
            try:
                p = finite_vector(changes["initial_position"], 3, "initial_position")
            except (TypeError, ValueError) as exc:
                return str(exc)
            if not self.robot.workspace.contains(p):
                ws = self.robot.workspace
                return (f"initial_position {p.tolist()} is outside the workspace "
                        f"{ws.low.tolist()}..{ws.high.tolist()}")
        return None

    def _apply(self, changes: dict[str, Any]) -> None:
        stepper = self.stepper
        self.values.update(changes)
        self.safety.watchdog.timeout = self._command_timeout(self.values)
        self.safety.watchdog.resume_after = self.values["resume_commands"]
        config = self.safety.acceptance.config
        config.clip_tolerance = self.values["clip_tolerance"]
        config.max_command_age = self.values["max_command_age"]
        config.future_tolerance = self.values["future_tolerance"]
        config.rate_limit = self.values["tension_rate_limit"]
        if "diagnostics_window" in changes:
            self.window = RecentWindow(changes["diagnostics_window"])
        for name, value in changes.items():
            if name == "initial_position":
                self.initial = np.asarray(value, dtype=np.float64)
            elif name == "physics_rate":
                self.plant.physics_dt = 1.0 / value
            elif name == "marker_rate":
                self._set_marker_rate(value)
            elif name == "sensor_noise":
                self.plant.realism.sensor_noise = value
            elif name == "actuation_noise":
                self.plant.realism.actuation_noise = value
            elif isinstance(stepper, RealTimeStepper):
                if name == "state_rate":
                    self._state_timer.timer_period_ns = int(1e9 / value)
                    self._state_timer.reset()
                elif name == "expected_command_period":
                    stepper.expected_command_period = value
            elif name == "control_period":
                stepper.step_ns = _step_ns(value)
            elif name == "lockstep_timeout":
                stepper.timeout = value

    def _set_marker_rate(self, rate: float) -> None:
        if self._marker_timer is not None:
            self.destroy_timer(self._marker_timer)
            self._marker_timer = None
        if rate > 0:
            self._marker_timer = self.create_timer(1.0 / rate, self._publish_markers)

    # ----------------------------------------------------------------------- commands
    def _on_command(self, msg: CableForces) -> None:
        """Cheap for a rejected command: no allocation beyond the checks, throttled logging."""
        stepper = self.stepper
        lockstep = isinstance(stepper, LockstepStepper)
        now = self.get_clock().now().nanoseconds
        tensions = self.safety.on_command(
            msg.tensions, stamp_to_ns(msg.header.stamp), now, time.monotonic(),
            stepper.sim_ns if isinstance(stepper, LockstepStepper) else None)
        self._report_events()
        if tensions is None:
            reason = self.safety.last_reason
            if reason is not None:
                self._throttled(lambda: f"rejected command from {msg.controller!r}: "
                                f"{reason.value} ({self.safety.acceptance.counts.rejected[reason]}"
                                f" so, {self.safety.acceptance.counts.rejected_total} in all)")
            return
        checked = stepper.check(tensions)  # the plant's own check: passes after acceptance
        assert checked.tensions is not None
        self.last_controller = msg.controller
        if lockstep:
            assert isinstance(stepper, LockstepStepper)
            if stepper.on_command(checked.tensions, stamp_to_ns(msg.header.stamp),
                                  time.monotonic()):
                self._guard_workspace()
                self._publish_step(stepper.sim_ns)
        else:
            assert isinstance(stepper, RealTimeStepper)
            gap = stepper.on_command(checked.tensions, now, time.monotonic())
            self._guard_workspace()
            if gap:
                self._publish_diagnostics()  # a gap is reported at once

    def _throttled(self, text: Any) -> None:
        """One warning a second at most; ``text`` is only formatted when it is logged."""
        mono = time.monotonic()
        if mono - self._last_log >= 1.0:
            self._last_log = mono
            self.get_logger().warning(text())

    def _report_events(self) -> None:
        """Each safety event: one log line (ERROR for a hold) and diagnostics at once."""
        events = self.safety.take_events()
        for hold, event in events:
            if hold:
                self.get_logger().error(event)
            else:
                self.get_logger().info(event)
        if events:
            if self.safety.holding:
                self.stepper.brake()
            self._publish_diagnostics()

    def _guard_workspace(self) -> None:
        stop = self.safety.check_position(self.plant.position[0])
        if stop is not None:
            self.stepper.brake(at=stop)
            self._report_events()

    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.safety.trigger_estop(f"{ESTOP_TOPIC} true")
            self._report_events()

    def _on_estop_service(self, request: Trigger.Request, response: Trigger.Response):
        new = self.safety.trigger_estop("~/estop service")
        self._report_events()
        response.success = True
        response.message = "e-stop latched" if new else "e-stop already latched"
        return response

    def _on_reset_estop(self, request: Trigger.Request, response: Trigger.Response):
        response.message = f"cleared: {self.safety.reset_faults()}"
        self._report_events()
        response.success = True
        return response

    def _realtime_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        assert isinstance(self.stepper, RealTimeStepper)
        if self.safety.tick(time.monotonic()):
            self.stepper.integrate_to(now)
            self._report_events()  # brakes where it is now
        self.stepper.integrate_to(now)
        self._guard_workspace()
        self.publish_state(now)
        self._diagnostics_due()

    def _diagnostics_due(self) -> None:
        """1 Hz from the tick: in lockstep a separate 1 s timer beside the 5 ms one fired only
        now and then under the EventsExecutor (2 in 6 s, measured on the code before)."""
        if time.monotonic() - self._last_diag >= 1.0:
            self._publish_diagnostics()

    def _lockstep_tick(self) -> None:
        stepper = self.stepper
        assert isinstance(stepper, LockstepStepper)
        waiting_for = stepper.sim_ns
        tick = stepper.tick(time.monotonic())
        if tick is Tick.TIMEOUT:
            self._guard_workspace()
            self._publish_diagnostics()  # a gap is reported at once
            self.get_logger().warning(
                f"no command for t={waiting_for * 1e-9:.3f} s within "
                f"{stepper.timeout} s: holding the last one ({stepper.counts.gaps} gaps)",
                throttle_duration_sec=1.0)
        if tick is not Tick.NOTHING:
            self._publish_step(stepper.sim_ns)
        self._diagnostics_due()

    def _publish_step(self, sim_ns: int) -> None:
        """Lockstep: the simulation time on /clock, then the state at it."""
        self.clock_pub.publish(Clock(clock=ns_to_stamp(sim_ns, Time)))
        self.publish_state(sim_ns)

    # ---------------------------------------------------------------------- outputs
    def publish_state(self, stamp_ns: int) -> None:
        p, v = self.plant.observe()
        msg = EndEffectorState()
        msg.header.stamp = ns_to_stamp(stamp_ns, Time)
        msg.header.frame_id = self.frame_id
        set_xyz(msg.position, p[0])
        set_xyz(msg.velocity, v[0])
        msg.cable_lengths = cable_lengths(self.robot.anchors, self.plant.position[0]).tolist()
        msg.tensions = self.plant.applied[0].tolist()
        self.state_pub.publish(msg)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        """Back to the start at rest; the workspace fault is cleared, a latched e-stop is not."""
        self.stepper.reset(self.initial)
        self.safety.watchdog.disarm()
        if self.safety.guard.clear():
            self.safety.events.append((False, "workspace fault cleared by ~/reset"))
        if self.safety.holding:
            self.stepper.brake()
        self._report_events()
        response.success = True
        response.message = f"reset to {self.initial.tolist()}" + (
            " (e-stop still latched)" if self.safety.estop.latched else "")
        return response

    def _publish_markers(self) -> None:
        self.marker_pub.publish(markers(self.robot, self.plant.position[0], self.frame_id,
                                        self.get_clock().now().to_msg()))

    def _publish_diagnostics(self) -> None:
        """The level now (safety.status's rule over ``diagnostics_window``), the holds and the
        cumulative counts, rejections by reason included."""
        mono = self._last_diag = time.monotonic()
        safety = self.safety
        totals = dict(safety.counts(), gaps=self.stepper.counts.gaps)
        recent = self.window.update(mono, totals)
        level, message = level_of(safety.faults(mono), recent)
        age = safety.watchdog.age(mono)
        watchdog = ("off" if safety.watchdog.timeout <= 0 else "holding"
                    if safety.watchdog.holding else "armed" if safety.watchdog.armed
                    else "waiting for the first command")
        values: dict[str, Any] = dict(
            totals, holding=safety.holding, braked=self.stepper.braked,
            estop=safety.estop.latched, workspace="fault" if safety.guard.tripped else "ok",
            watchdog=watchdog, command_timeout=safety.watchdog.timeout,
            last_command_age="none" if age is None else f"{age:.3f}",
            controller=self.last_controller)
        values.update({f"recent_{k}": v for k, v in recent.items() if k in
                       ("commands", "rejected", "clipped", "rate_limited", "gaps")})
        status = DiagnosticStatus(level=bytes([int(level)]), name="cdpr/sim_node",
                                  message=message, hardware_id=self.robot.name)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
