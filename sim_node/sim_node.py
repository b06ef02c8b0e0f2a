"""``sim_node``: the simulated robot. Cable tension commands in, end-effector state out.

Real-time mode: the plant is integrated up to the current time whenever a command arrives
(so each command acts from its arrival, zero-order hold) and on every state tick.
Lockstep mode: the node owns ``/clock``; it advances exactly one ``control_period`` when the
command computed from the current state (same stamp) has arrived, or when ``lockstep_timeout``
of wall time passes (the held command is then reused and a gap counted). The rules are
:mod:`cdpr_ros.model.simulator`'s; this node wires them to topics, timers and parameters.

Safety (:mod:`cdpr_ros.safety` through :class:`~cdpr_ros.ros.robot_boundary.RobotBoundary`,
the same boundary ``servo_driver`` has): every command passes
the acceptance checks (length, stamp age / future / order, or the lockstep step's stamp, finite,
range with a clip tolerance, optional rate limit); the watchdog holds (brakes) after
``command_timeout`` without a valid command (by default 2.5 periods learned from the commands:
:mod:`cdpr_ros.safety.command_period`) and resumes after ``resume_commands`` consecutive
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
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cdpr_ros.model.dynamics import INTEGRATION_MODES, Plant, Realism
from cdpr_ros.model.kinematics import cable_lengths
from cdpr_ros.model.robot import load_robot
from cdpr_ros.model.simulator import LockstepStepper, RealTimeStepper, Tick
from cdpr_ros.ros import robot_boundary
from cdpr_ros.ros.contract import MARKER_QOS, MARKERS_TOPIC, STATE_QOS, STATE_TOPIC
from cdpr_ros.ros.conversions import ns_to_stamp, set_xyz, stamp_to_ns
from cdpr_ros.ros.introspection import INTROSPECTION
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector, period_of
from cdpr_ros.ros.robot_boundary import RobotBoundary
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING
from sim_node.markers import markers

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
    Param("sensor_noise", 0.0, "position noise std", unit="m", low=0.0, high=0.1),
    Param("actuation_noise", 0.0, "tension noise std", unit="N", low=0.0, high=10.0),
    Param("mass_error", 0.0, "true mass / model mass - 1", low=-0.9, high=10.0,
          read_only=True),
) + robot_boundary.PARAMETERS + SCHEDULING + INTROSPECTION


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
        self.values = values
        self.state_pub = self.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, MARKER_QOS)

        self.stepper: LockstepStepper | RealTimeStepper
        lockstep = bool(values["lockstep"])
        steps: LockstepStepper | None = None
        if lockstep:
            self.stepper = steps = LockstepStepper(
                self.plant, _step_ns(values["control_period"]), values["lockstep_timeout"],
                time.monotonic())
        else:
            self.stepper = RealTimeStepper(
                self.plant, self.get_clock().now().nanoseconds,
                values["hold_until_first_command"], values["expected_command_period"])
        stepper = self.stepper
        self.boundary = RobotBoundary(
            self, self.robot, values, stepper, self._on_accepted, status_name="cdpr/sim_node",
            lockstep=lockstep,
            expected_stamp=None if steps is None else (lambda: steps.sim_ns),
            extra_counts=lambda: {"gaps": self.stepper.counts.gaps},
            before_command=None if lockstep else self._tick_if_due)
        self.safety = self.boundary.safety
        self.create_service(Trigger, "~/reset", self._on_reset)
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)

        self._marker_timer: Timer | None = None
        self._set_marker_rate(values["marker_rate"])
        if steps is not None:
            self.clock_pub = self.create_publisher(Clock, "/clock", 10)
            self._publish_step(steps.sim_ns)
            self.create_timer(0.005, self._lockstep_tick)
            how = f"lockstep at {values['control_period']} s"
        else:
            self._state_period = period_of(values["state_rate"])
            self._last_tick = -1e9
            self._state_timer = self.create_timer(self._state_period, self._on_state_timer)
            how = f"real time, watchdog {self.boundary.describe_timeout()}"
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
        self.values.update(changes)
        self.boundary.apply_parameters(changes)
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
                    self._state_period = period_of(value)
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
    def _on_accepted(self, tensions: np.ndarray, msg: CableForces, now_ns: int) -> None:
        """A command the safety layer passed: from now on (real time) or for this step."""
        stepper = self.stepper
        checked = stepper.check(tensions)  # the plant's own check: passes after acceptance
        assert checked.tensions is not None
        if isinstance(stepper, LockstepStepper):
            if stepper.on_command(checked.tensions, stamp_to_ns(msg.header.stamp),
                                  time.monotonic()):
                self.boundary.guard(self.plant.position[0])
                self._publish_step(stepper.sim_ns)
        else:
            gap = stepper.on_command(checked.tensions, now_ns, time.monotonic())
            self.boundary.guard(self.plant.position[0])
            if gap:
                self.boundary.publish_diagnostics()  # a gap is reported at once

    def _on_state_timer(self) -> None:
        """The state loop's timer; skipped if a command callback ran the tick just before."""
        if time.monotonic() - self._last_tick >= 0.5 * self._state_period:
            self._realtime_tick()

    def _tick_if_due(self) -> None:
        """Before each command: the state tick if it is a period late. Under the EventsExecutor
        a timer waits behind queued command events, so a 5 kHz flood delayed the state by up
        to 1.8 s; served from here, the state loop runs at its rate whatever the queue holds."""
        if time.monotonic() - self._last_tick >= self._state_period:
            self._realtime_tick()

    def _realtime_tick(self) -> None:
        self._last_tick = time.monotonic()
        now = self.get_clock().now().nanoseconds
        assert isinstance(self.stepper, RealTimeStepper)
        if self.boundary.tick():
            self.stepper.integrate_to(now)
            self.boundary.report_events()  # brakes where it is now
        self.stepper.integrate_to(now)
        self.boundary.guard(self.plant.position[0])
        self.publish_state(now)
        self.boundary.diagnostics_due()

    def _lockstep_tick(self) -> None:
        stepper = self.stepper
        assert isinstance(stepper, LockstepStepper)
        waiting_for = stepper.sim_ns
        tick = stepper.tick(time.monotonic())
        if tick is Tick.TIMEOUT:
            self.boundary.guard(self.plant.position[0])
            self.boundary.publish_diagnostics()  # a gap is reported at once
            self.get_logger().warning(
                f"no command for t={waiting_for * 1e-9:.3f} s within "
                f"{stepper.timeout} s: holding the last one ({stepper.counts.gaps} gaps)",
                throttle_duration_sec=1.0)
        if tick is not Tick.NOTHING:
            self._publish_step(stepper.sim_ns)
        self.boundary.diagnostics_due()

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

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        """Back to the start at rest; the workspace fault is cleared, a latched e-stop is not."""
        self.stepper.reset(self.initial)
        self.safety.watchdog.disarm()
        if self.safety.guard.clear():
            self.safety.events.append((False, "workspace fault cleared by ~/reset"))
        if self.safety.holding:
            self.stepper.brake()
        self.boundary.report_events()
        response.success = True
        response.message = f"reset to {self.initial.tolist()}" + (
            " (e-stop still latched)" if self.safety.estop.latched else "")
        return response

    def _publish_markers(self) -> None:
        self.marker_pub.publish(markers(self.robot, self.plant.position[0], self.frame_id,
                                        self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
