"""``sim_node``: the simulated robot. Cable tension commands in, end-effector state out.

Real-time mode: the plant is integrated up to the current time whenever a command arrives
(so each command acts from its arrival, zero-order hold) and on every state tick.
Lockstep mode: the node owns ``/clock``; it advances exactly one ``control_period`` when the
command computed from the current state (same stamp) has arrived, or when ``lockstep_timeout``
of wall time passes (the held command is then reused and a gap counted).

A hardware driver that replaces this node must provide the same contract: subscribe to
``cdpr/cable_forces`` (cdpr_msgs/CableForces, N), publish ``cdpr/state``
(cdpr_msgs/EndEffectorState) at a steady rate with the sampling time in the stamp.
"""

from __future__ import annotations

import time

import numpy as np
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import CableForces, EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from cdpr_ros.model.dynamics import INTEGRATION_MODES, Plant, Realism
from cdpr_ros.model.kinematics import cable_lengths
from cdpr_ros.model.robot import load_robot
from cdpr_ros.ros.contract import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    MARKER_QOS,
    MARKERS_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns
from cdpr_ros.ros.params import accepted, describe, finite_vector, period_of, rejected
from cdpr_ros.ros.runner import run_node


class SimNode(Node):
    """Point-mass CDPR simulator over the ROS-free core's :class:`Plant`."""

    def __init__(self) -> None:
        super().__init__("sim_node")
        self.declare_parameter("robot", "cdpr4", describe(
            "robot description: a name in config/ (cdpr4, cdpr8) or a YAML path", read_only=True))
        self.declare_parameter("frame_id", "world", describe("frame of the state", read_only=True))
        self.declare_parameter("initial_position", [0.0, 0.0, 1.0], describe(
            "start (and reset) position of the end effector, m"))
        self.declare_parameter("integration_mode", "fine", describe(
            "fine (velocity-Verlet sub-steps at physics_rate) or paper (Euler at the period; "
            "step-exact with the paper only in lockstep)", read_only=True,
            constraints="fine | paper"))
        self.declare_parameter("physics_rate", 1000.0, describe(
            "sub-step rate of the fine integrator, Hz", low=10.0, high=100000.0))
        self.declare_parameter("state_rate", 100.0, describe(
            "state publication rate in real time, Hz", low=1.0, high=2000.0))
        self.declare_parameter("marker_rate", 10.0, describe(
            "RViz marker rate, Hz (0 = off)", low=0.0, high=60.0))
        self.declare_parameter("lockstep", False, describe(
            "advance one control_period per received command, publishing /clock",
            read_only=True))
        self.declare_parameter("control_period", 0.1, describe(
            "lockstep step, s", low=0.001, high=2.0))
        self.declare_parameter("lockstep_timeout", 1.0, describe(
            "lockstep: wall seconds to wait for a command before stepping with the held one",
            low=0.001, high=60.0))
        self.declare_parameter("hold_until_first_command", True, describe(
            "keep the end effector still (drives braked) until the first valid command",
            read_only=True))
        self.declare_parameter("expected_command_period", 0.0, describe(
            "real time: count a gap when commands are further apart than 1.5 x this, s "
            "(0 = off)", low=0.0, high=10.0))
        self.declare_parameter("sensor_noise", 0.0, describe(
            "position noise std, m", low=0.0, high=0.1))
        self.declare_parameter("actuation_noise", 0.0, describe(
            "tension noise std, N", low=0.0, high=10.0))
        self.declare_parameter("mass_error", 0.0, describe(
            "true mass / model mass - 1", low=-0.9, high=10.0, read_only=True))

        self.robot = load_robot(self.get_parameter("robot").value)
        mode = self.get_parameter("integration_mode").value
        if mode not in INTEGRATION_MODES:
            raise ValueError(f"integration_mode must be one of {INTEGRATION_MODES}, got {mode!r}")
        self.frame_id = self.get_parameter("frame_id").value
        self.initial = finite_vector(self.get_parameter("initial_position").value, 3,
                                     "initial_position")
        self._check_inside(self.initial)
        self.plant = Plant(
            self.robot, 1, mode, 1.0 / self.get_parameter("physics_rate").value,
            Realism(mass_error=self.get_parameter("mass_error").value,
                    sensor_noise=self.get_parameter("sensor_noise").value,
                    actuation_noise=self.get_parameter("actuation_noise").value))
        self.plant.reset(self.initial[None])
        self.command = np.zeros(self.robot.n_cables)
        self.lockstep = bool(self.get_parameter("lockstep").value)
        self.period = float(self.get_parameter("control_period").value)
        self.timeout = float(self.get_parameter("lockstep_timeout").value)
        self.expected_period = float(self.get_parameter("expected_command_period").value)

        self.braked = bool(self.get_parameter("hold_until_first_command").value)
        self.counts = {"commands": 0, "rejected": 0, "clipped": 0, "gaps": 0}
        self.last_controller = ""
        self._last_arrival: float | None = None

        self.state_pub = self.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKER_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(CableForces, COMMAND_TOPIC, self._on_command, COMMAND_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._marker_timer = None
        self._set_marker_rate(self.get_parameter("marker_rate").value)
        self.create_timer(1.0, self._publish_diagnostics)
        if self.lockstep:
            self.clock_pub = self.create_publisher(Clock, "/clock", 10)
            self.sim_ns = 0
            self.waiting_since = time.monotonic()
            self.started = False
            self.step_ns = int(round(self.period * 1e9))
            self._publish_clock()
            self.publish_state(self.sim_ns)
            self._lockstep_timer = self.create_timer(0.005, self._lockstep_tick)
        else:
            self.last_ns = self.get_clock().now().nanoseconds
            self._state_timer = self.create_timer(period_of(
                self.get_parameter("state_rate").value), self._realtime_tick)
        self.get_logger().info(
            f"{self.robot.name}: {self.robot.n_cables} cables, {mode} physics, "
            f"{'lockstep at ' + str(self.period) + ' s' if self.lockstep else 'real time'}")

    # -------------------------------------------------------------------- parameters
    def _check_inside(self, p: np.ndarray) -> None:
        if not self.robot.workspace.contains(p):
            ws = self.robot.workspace
            raise ValueError(f"initial_position {p.tolist()} is outside the workspace "
                             f"{ws.low.tolist()}..{ws.high.tolist()}")

    def _on_set_parameters(self, params: list[Parameter]):
        for param in params:
            if param.name == "initial_position":
                try:
                    p = finite_vector(param.value, 3, "initial_position")
                    self._check_inside(p)
                except (TypeError, ValueError) as exc:
                    return rejected(str(exc))
            # Types and numeric ranges (NaN included) are enforced by the descriptors.
        for param in params:  # all valid: apply
            if param.name == "initial_position":
                self.initial = np.asarray(param.value, dtype=np.float64)
            elif param.name == "physics_rate":
                self.plant.physics_dt = 1.0 / param.value
            elif param.name == "state_rate" and not self.lockstep:
                self._state_timer.timer_period_ns = int(1e9 / param.value)
                self._state_timer.reset()
            elif param.name == "marker_rate":
                self._set_marker_rate(param.value)
            elif param.name == "control_period":
                self.period = param.value
                if self.lockstep:
                    self.step_ns = int(round(param.value * 1e9))
            elif param.name == "lockstep_timeout":
                self.timeout = param.value
            elif param.name == "expected_command_period":
                self.expected_period = param.value
            elif param.name == "sensor_noise":
                self.plant.realism.sensor_noise = param.value
            elif param.name == "actuation_noise":
                self.plant.realism.actuation_noise = param.value
        return accepted()

    def _set_marker_rate(self, rate: float) -> None:
        if self._marker_timer is not None:
            self.destroy_timer(self._marker_timer)
            self._marker_timer = None
        if rate > 0:
            self._marker_timer = self.create_timer(1.0 / rate, self._publish_markers)

    # ----------------------------------------------------------------------- commands
    def _validate(self, msg: CableForces) -> np.ndarray | None:
        tensions = np.asarray(msg.tensions, dtype=np.float64)
        if tensions.shape != (self.robot.n_cables,) or not np.all(np.isfinite(tensions)):
            self.counts["rejected"] += 1
            self.get_logger().warning(
                f"rejected command from {msg.controller!r}: need {self.robot.n_cables} finite "
                f"tensions, got {list(msg.tensions)} ({self.counts['rejected']} rejected)",
                throttle_duration_sec=1.0)
            return None
        clipped = self.plant.clip(tensions)
        if np.any(clipped != tensions):
            self.counts["clipped"] += 1
            self.get_logger().warning(
                f"clipped command from {msg.controller!r} to [{self.robot.tension_min}, "
                f"{self.robot.tension_max}] N ({self.counts['clipped']} clipped)",
                throttle_duration_sec=1.0)
        return clipped

    def _on_command(self, msg: CableForces) -> None:
        tensions = self._validate(msg)
        if tensions is None:
            return
        self.counts["commands"] += 1
        self.last_controller = msg.controller
        if self.lockstep:
            if stamp_to_ns(msg.header.stamp) == self.sim_ns:
                self.command = tensions
                self._advance_lockstep()
            return
        now_wall = time.monotonic()
        if (self.expected_period > 0 and self._last_arrival is not None
                and now_wall - self._last_arrival > 1.5 * self.expected_period):
            self._count_gap()
        self._last_arrival = now_wall
        self._integrate_to(self.get_clock().now().nanoseconds)
        self.command = tensions
        self.braked = False

    # --------------------------------------------------------------------- real time
    def _integrate_to(self, now_ns: int) -> None:
        dt = (now_ns - self.last_ns) * 1e-9
        if dt > 0:
            if not self.braked:
                self.plant.step(self.command[None], dt)
            self.last_ns = now_ns

    def _realtime_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        self._integrate_to(now)
        self.publish_state(now)

    # ---------------------------------------------------------------------- lockstep
    def _publish_clock(self) -> None:
        self.clock_pub.publish(Clock(clock=ns_to_stamp(self.sim_ns, Time)))

    def _advance_lockstep(self) -> None:
        self.plant.step(self.command[None], self.step_ns * 1e-9)
        self.sim_ns += self.step_ns
        self.started = True
        self.waiting_since = time.monotonic()
        self._publish_clock()
        self.publish_state(self.sim_ns)

    def _lockstep_tick(self) -> None:
        waited = time.monotonic() - self.waiting_since
        if not self.started:
            if waited > 0.5:  # nobody answered yet: say the first state again
                self.waiting_since = time.monotonic()
                self._publish_clock()
                self.publish_state(self.sim_ns)
            return
        if waited > self.timeout:
            self._count_gap()
            self.get_logger().warning(
                f"no command for t={self.sim_ns * 1e-9:.3f} s within {self.timeout} s: holding "
                f"the last one ({self.counts['gaps']} gaps)", throttle_duration_sec=1.0)
            self._advance_lockstep()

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
        self.plant.reset(self.initial[None])
        self.command = np.zeros(self.robot.n_cables)
        self.braked = bool(self.get_parameter("hold_until_first_command").value)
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

    def _count_gap(self) -> None:
        """A control period without a fresh command: count it and report at once."""
        self.counts["gaps"] += 1
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name="cdpr/sim_node",
                                  message="running", hardware_id=self.robot.name)
        if self.counts["rejected"] or self.counts["gaps"]:
            status.level = DiagnosticStatus.WARN
            status.message = "rejected commands or gaps"
        values = dict(self.counts, controller=self.last_controller)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
