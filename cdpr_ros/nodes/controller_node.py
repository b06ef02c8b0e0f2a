"""Base of the controller nodes: state and setpoint in, stamped cable forces out.

``trigger: timer`` (real time): a timer at ``control_rate`` arms the controller and the next
state to arrive is used at once, so each command is computed from a state one transport
latency old rather than up to one state period old. ``trigger: state`` (lockstep): one command
per new state stamp, computed as soon as the setpoint of that same stamp is there, so a
lockstep run is deterministic (setpoints are kept by stamp, so a source that runs ahead of the
sim, e.g. a bag_player replaying recorded setpoints, is paired right too). Either way the
command carries the stamp of the state it was computed from.
"""

from __future__ import annotations

import time
from abc import abstractmethod

import numpy as np
from cdpr_msgs.msg import CableForces, EndEffectorState, TrajectorySetpoint
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from cdpr_ros.control.base import Controller, Setpoint, State
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.ros.contract import (
    COMMAND_QOS,
    COMMAND_TOPIC,
    SETPOINT_QOS,
    SETPOINT_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.conversions import stamp_to_ns, xyz
from cdpr_ros.ros.params import accepted, describe, rejected

LOCKSTEP_SETPOINTS = 1000  # trigger: state keeps this many setpoints, by stamp


class ControllerNode(Node):
    """Runs a :class:`Controller` in the loop; subclasses build the controller."""

    def __init__(self, node_name: str, default_name: str) -> None:
        super().__init__(node_name)
        self.declare_parameter("robot", "cdpr4", describe(
            "robot description name or YAML path", read_only=True))
        self.declare_parameter("control_rate", 10.0, describe(
            "control rate, Hz (runtime changeable)", low=0.5, high=1000.0))
        self.declare_parameter("trigger", "timer", describe(
            "timer: compute at control_rate from the newest inputs; state: once per new state "
            "stamp with the setpoint of that stamp (lockstep)", read_only=True,
            constraints="timer | state"))
        self.declare_parameter("output_topic", COMMAND_TOPIC, describe(
            "where commands go (cdpr/<name>/cable_forces behind a command_arbiter)",
            read_only=True))
        self.declare_parameter("controller_name", default_name, describe(
            "name written into each command's controller field"))
        self.robot: RobotDescription = load_robot(self.get_parameter("robot").value)
        self.trigger = self.get_parameter("trigger").value
        if self.trigger not in ("timer", "state"):
            raise ValueError(f"trigger must be 'timer' or 'state', got {self.trigger!r}")
        self.controller_name = self.get_parameter("controller_name").value
        self._dt = 1.0 / self.get_parameter("control_rate").value
        self.state: EndEffectorState | None = None
        self.setpoint: TrajectorySetpoint | None = None
        self.hold: Setpoint | None = None
        self.last_stamp = -1
        self.compute_times: list[float] = []
        self.pub = self.create_publisher(CableForces, self.get_parameter("output_topic").value,
                                         COMMAND_QOS)
        self.create_subscription(EndEffectorState, STATE_TOPIC, self._on_state, STATE_QOS)
        self.setpoints: dict[int, TrajectorySetpoint] = {}  # trigger: state: stamp -> setpoint
        setpoint_qos = SETPOINT_QOS
        if self.trigger == "state":  # a burst of setpoints ahead of the sim: none dropped
            setpoint_qos = QoSProfile(depth=LOCKSTEP_SETPOINTS, history=SETPOINT_QOS.history,
                                      reliability=SETPOINT_QOS.reliability,
                                      durability=SETPOINT_QOS.durability)
        self.create_subscription(TrajectorySetpoint, SETPOINT_TOPIC, self._on_setpoint,
                                 setpoint_qos)
        self.timer = None
        self.armed = False

    def start(self) -> None:
        """Call at the end of the subclass constructor: starts the loop and parameter checks."""
        if self.trigger == "timer":
            self.timer = self.create_timer(self.dt, self._on_timer)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # ----------------------------------------------------------------- subclass API
    @property
    @abstractmethod
    def controller(self) -> Controller: ...

    def validate_parameters(self, changes: dict[str, object]) -> str | None:
        """Reason to reject a set of parameter changes (name -> new value), or None."""
        return None

    def apply_parameters(self, changes: dict[str, object]) -> None:
        """Apply accepted changes (called before the node's parameters hold the new values)."""

    def value(self, name: str, changes: dict[str, object]) -> object:
        """A parameter's value once ``changes`` are applied."""
        return changes[name] if name in changes else self.get_parameter(name).value

    @property
    def dt(self) -> float:
        """Control period, s (follows control_rate)."""
        return self._dt

    # ------------------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Parameter]):
        changes = {p.name: p.value for p in params}
        reason = self.validate_parameters(changes)
        if reason:
            return rejected(reason)
        if "control_rate" in changes:
            self._dt = 1.0 / float(changes["control_rate"])
            if self.timer is not None:
                self.timer.timer_period_ns = int(round(1e9 / changes["control_rate"]))
                self.timer.reset()
        if "controller_name" in changes:
            self.controller_name = str(changes["controller_name"])
        self.apply_parameters(changes)
        return accepted()

    # ------------------------------------------------------------------------ inputs
    def _on_state(self, msg: EndEffectorState) -> None:
        p, v = xyz(msg.position), xyz(msg.velocity)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            self.get_logger().warning("ignoring a state with non-finite values",
                                      throttle_duration_sec=1.0)
            return
        self.state = msg
        if self.hold is None:
            self.hold = Setpoint(p)  # until a setpoint arrives, hold where the robot is
        if self.trigger == "state":
            self._try_lockstep()
        elif self.armed:
            self.armed = False
            self._compute_and_publish()

    def _on_setpoint(self, msg: TrajectorySetpoint) -> None:
        values = np.concatenate([xyz(msg.position), xyz(msg.velocity), xyz(msg.acceleration)])
        if not np.all(np.isfinite(values)):
            self.get_logger().warning("ignoring a setpoint with non-finite values",
                                      throttle_duration_sec=1.0)
            return
        self.setpoint = msg
        if self.trigger == "state":
            self.setpoints[stamp_to_ns(msg.header.stamp)] = msg
            if len(self.setpoints) > LOCKSTEP_SETPOINTS:
                del self.setpoints[next(iter(self.setpoints))]  # the oldest received
            self._try_lockstep()

    def _try_lockstep(self) -> None:
        if self.state is None:
            return
        stamp = stamp_to_ns(self.state.header.stamp)
        setpoint = self.setpoints.get(stamp)
        if stamp <= self.last_stamp or setpoint is None:
            return
        self.setpoint = setpoint
        self._compute_and_publish()

    def _on_timer(self) -> None:
        self.armed = True

    # ---------------------------------------------------------------------- control
    def current_setpoint(self) -> Setpoint:
        """The reference at the stamp of the state in use.

        Setpoints are samples of a smooth reference with its derivatives; the newest one is
        carried forward (or back) to the state's stamp by its velocity and acceleration, so
        the controller never chases a reference that is one publication period old. Waypoint
        and hold setpoints (zero derivatives) are used as they are.
        """
        if self.setpoint is None:
            assert self.hold is not None
            return self.hold
        sp = self.setpoint
        p, v, a = xyz(sp.position), xyz(sp.velocity), xyz(sp.acceleration)
        if self.state is not None and not sp.final:
            lag = (stamp_to_ns(self.state.header.stamp) - stamp_to_ns(sp.header.stamp)) * 1e-9
            if 0.0 < abs(lag) <= 1.0:
                p = p + v * lag + 0.5 * a * lag * lag
                v = v + a * lag
        return Setpoint(p, v, a)

    def _compute_and_publish(self) -> None:
        state = self.state
        assert state is not None
        start = time.perf_counter()
        tensions = self.controller.compute(State(xyz(state.position), xyz(state.velocity)),
                                           self.current_setpoint(), self.dt)
        self.compute_times.append(time.perf_counter() - start)
        if len(self.compute_times) > 1000:
            del self.compute_times[:500]
        self.last_stamp = stamp_to_ns(state.header.stamp)
        msg = CableForces(controller=self.controller_name)
        msg.header.stamp = state.header.stamp
        msg.header.frame_id = state.header.frame_id
        msg.tensions = [float(t) for t in tensions]
        self.pub.publish(msg)
