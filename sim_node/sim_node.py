"""``sim_node``: the simulated robot. Cable tension commands in, end-effector state out.

Real-time mode: the plant is integrated up to the current time whenever a command arrives
(so each command acts from its arrival, zero-order hold) and on every state tick.
Lockstep mode: the node owns ``/clock``; it advances exactly one ``control_period`` when the
command computed from the current state (same stamp) has arrived, or when ``lockstep_timeout``
of wall time passes (the held command is then reused and a gap counted). The rules are
:mod:`cdpr_ros.model.simulator`'s; this node wires them to topics, timers and parameters.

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
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from cdpr_ros.model.dynamics import INTEGRATION_MODES, Plant, Realism
from cdpr_ros.model.kinematics import cable_lengths
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.simulator import LockstepStepper, RealTimeStepper, Tick
from cdpr_ros.ros.contract import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    MARKER_QOS,
    MARKERS_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector, period_of
from cdpr_ros.ros.runner import run_node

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
        self.create_subscription(CableForces, COMMAND_TOPIC, self._on_command, COMMAND_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)

        self._marker_timer: Timer | None = None
        self._set_marker_rate(values["marker_rate"])
        self.create_timer(1.0, self._publish_diagnostics)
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
            how = "real time"
        self.get_logger().info(f"{self.robot.name}: {self.robot.n_cables} cables, "
                               f"{values['integration_mode']} physics, {how}")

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
        checked = self.stepper.check(msg.tensions)
        counts = self.stepper.counts
        if checked.tensions is None:
            self.get_logger().warning(
                f"rejected command from {msg.controller!r}: need {self.robot.n_cables} finite "
                f"tensions, got {list(msg.tensions)} ({counts.rejected} rejected)",
                throttle_duration_sec=1.0)
            return
        if checked.clipped:
            self.get_logger().warning(
                f"clipped command from {msg.controller!r} to [{self.robot.tension_min}, "
                f"{self.robot.tension_max}] N ({counts.clipped} clipped)",
                throttle_duration_sec=1.0)
        self.last_controller = msg.controller
        if isinstance(self.stepper, LockstepStepper):
            if self.stepper.on_command(checked.tensions, stamp_to_ns(msg.header.stamp),
                                       time.monotonic()):
                self._publish_step(self.stepper.sim_ns)
        elif self.stepper.on_command(checked.tensions, self.get_clock().now().nanoseconds,
                                     time.monotonic()):
            self._publish_diagnostics()  # a gap is reported at once

    def _realtime_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        assert isinstance(self.stepper, RealTimeStepper)
        self.stepper.integrate_to(now)
        self.publish_state(now)

    def _lockstep_tick(self) -> None:
        stepper = self.stepper
        assert isinstance(stepper, LockstepStepper)
        waiting_for = stepper.sim_ns
        tick = stepper.tick(time.monotonic())
        if tick is Tick.TIMEOUT:
            self._publish_diagnostics()  # a gap is reported at once
            self.get_logger().warning(
                f"no command for t={waiting_for * 1e-9:.3f} s within "
                f"{stepper.timeout} s: holding the last one ({stepper.counts.gaps} gaps)",
                throttle_duration_sec=1.0)
        if tick is not Tick.NOTHING:
            self._publish_step(stepper.sim_ns)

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
        self.stepper.reset(self.initial)
        response.success = True
        response.message = f"reset to {self.initial.tolist()}"
        return response

    def _publish_markers(self) -> None:
        stamp = self.get_clock().now().to_msg()
        p = self.plant.position[0]
        cables = Marker(ns="cables", id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        cables.scale.x = 0.005
        cables.color = ColorRGBA(r=0.9, g=0.9, b=0.2, a=1.0)
        end = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        for anchor in self.robot.anchors:
            cables.points += [Point(x=float(anchor[0]), y=float(anchor[1]),
                                    z=float(anchor[2])), end]
        effector = Marker(ns="end_effector", id=1, type=Marker.SPHERE, action=Marker.ADD)
        effector.pose.position = end
        effector.pose.orientation.w = 1.0
        effector.scale.x = effector.scale.y = effector.scale.z = 0.05
        effector.color = ColorRGBA(r=0.2, g=0.5, b=1.0, a=1.0)
        exits = Marker(ns="exit_points", id=2, type=Marker.SPHERE_LIST, action=Marker.ADD)
        exits.scale.x = exits.scale.y = exits.scale.z = 0.04
        exits.color = ColorRGBA(r=1.0, g=0.3, b=0.3, a=1.0)
        exits.points = [Point(x=float(a[0]), y=float(a[1]), z=float(a[2]))
                        for a in self.robot.anchors]
        exits.pose.orientation.w = cables.pose.orientation.w = 1.0
        for m in (cables, effector, exits):
            m.header.stamp = stamp
            m.header.frame_id = self.frame_id
        self.marker_pub.publish(MarkerArray(markers=[cables, effector, exits]))

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name="cdpr/sim_node",
                                  message="running", hardware_id=self.robot.name)
        counts = self.stepper.counts
        if counts.rejected or counts.gaps:
            status.level = DiagnosticStatus.WARN
            status.message = "rejected commands or gaps"
        values = dict(counts.as_dict(), controller=self.last_controller)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
