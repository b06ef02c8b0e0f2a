"""``sim_node``: the simulated robot. Cable tension commands in, end-effector state out.

Real-time mode: the plant is integrated up to the current time whenever a command arrives
(so each command acts from its arrival, zero-order hold) and on every state tick.
Lockstep mode: the node owns ``/clock``; it advances exactly one ``control_period`` when the
command computed from the current state (same stamp) has arrived, or when ``lockstep_timeout``
of wall time passes (the held command is then reused and a gap counted). The rules are
:mod:`cdpr_ros.simulation.steppers`'s; this node wires them to topics, timers and parameters.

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

The plant (``plant``): ``point``, the point mass of :mod:`cdpr_ros.model.dynamics`
(``integration_mode``), or ``mujoco``, :class:`~cdpr_ros.model.mujoco_plant.MujocoPlant`
(the model built from the robot YAML, or a user's MJCF through the mapping file
``mujoco_model``): the state then says each cable's real length and its real tension at the
end effector. Beside each state the pose and twist go out as ``nav_msgs/Odometry`` on
``cdpr/odometry`` (same stamp; identity orientation for a point mass):
:mod:`cdpr_ros.ros.odometry`.

A hardware driver that replaces this node must provide the same contract: subscribe to
``cdpr/cable_forces`` (cdpr_msgs/CableForces, N), publish ``cdpr/state``
(cdpr_msgs/EndEffectorState) at a steady rate with the sampling time in the stamp.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from cdpr_msgs.msg import EndEffectorState
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from cdpr_ros.model.dynamics import INTEGRATION_MODES, Realism
from cdpr_ros.model.kinematics import cable_lengths
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.plants import AnyPlant, make_plant
from cdpr_ros.model.robot import RobotDescription, load_robot
from cdpr_ros.ros import robot_boundary
from cdpr_ros.ros.contract import (
    MARKER_QOS,
    MARKERS_TOPIC,
    ODOMETRY_QOS,
    ODOMETRY_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
)
from cdpr_ros.ros.conversions import ns_to_stamp
from cdpr_ros.ros.introspection import INTROSPECTION
from cdpr_ros.ros.odometry import odometry
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector, period_of
from cdpr_ros.ros.raw_cdr import RawCableForces, RawState, encode_state, split_stamp
from cdpr_ros.ros.robot_boundary import RobotBoundary
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING
from cdpr_ros.simulation.steppers import LockstepStepper, RealTimeStepper, Tick
from sim_node.markers import plant_markers

PLANTS = ("point", "mujoco")
"""What ``plant`` may name: the point mass (``integration_mode`` says how) or MuJoCo."""

PARAMETERS = ParameterTable(
    Param("robot", "cdpr4",
          "robot description: a name in config/ (cdpr4, cdpr8) or a YAML path", read_only=True),
    Param("frame_id", "world", "frame of the state", read_only=True),
    Param("plant", "point",
          "point (the point mass, integration_mode) or mujoco (MuJoCo: box, pulleys, drums, "
          "elastic cables as the robot YAML says, or mujoco_model)", choices=PLANTS,
          read_only=True),
    Param("mujoco_model", "",
          "plant mujoco: a mapping YAML for a user's own MJCF (empty: the model built from "
          "the robot YAML)", read_only=True),
    Param("initial_position", [0.0, 0.0, 1.0],
          "start (and reset) position of the end effector", unit="m"),
    Param("integration_mode", "fine",
          "plant point: fine (velocity-Verlet sub-steps at physics_rate) or paper (Euler at "
          "the period; step-exact with the paper only in lockstep)", choices=INTEGRATION_MODES,
          read_only=True),
    Param("physics_rate", 1000.0, "sub-step rate of the fine integrator and of MuJoCo",
          unit="Hz", low=10.0, high=100000.0),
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
    Param("tilt_limit", 0.0, "hold (brake the drums) before the end effector's tilt from "
          "upright reaches this (MuJoCo plant; 0 = off); cleared by ~/reset", unit="rad",
          low=0.0, high=math.pi),
) + robot_boundary.PARAMETERS + SCHEDULING + INTROSPECTION


def _step_ns(period: float) -> int:
    return int(round(period * 1e9))


def build_plant(robot: RobotDescription, values: dict[str, Any]) -> AnyPlant:
    """The one robot the parameters ``values`` describe (``plant``, ``integration_mode``,
    ``mujoco_model``, ``physics_rate`` and the realism ones)."""
    realism = Realism(mass_error=values["mass_error"], sensor_noise=values["sensor_noise"],
                      actuation_noise=values["actuation_noise"])
    dt = 1.0 / values["physics_rate"]
    if values["plant"] == "point":
        return make_plant(robot, 1, values["integration_mode"], dt, realism)
    return make_plant(robot, 1, "mujoco", dt, realism, mjcf=values["mujoco_model"] or None)


def describe_plant(values: dict[str, Any]) -> str:
    """The plant in a few words, for the start-up line."""
    if values["plant"] == "point":
        return f"point-mass {values['integration_mode']} physics"
    model = values["mujoco_model"]
    return f"MuJoCo physics ({model if model else 'model from the robot description'})"


class SimNode(Node):
    """CDPR simulator: a point-mass :class:`Plant` or a :class:`MujocoPlant` stepped in real
    time or in lockstep."""

    def __init__(self) -> None:
        super().__init__("sim_node")
        values = PARAMETERS.declare(self)
        self.robot = load_robot(values["robot"])
        reason = self._validate(values, values)
        if reason:
            raise ValueError(reason)
        self.frame_id = values["frame_id"]
        self.initial = np.asarray(values["initial_position"], dtype=np.float64)
        self.plant: AnyPlant = build_plant(self.robot, values)
        self.plant.reset(self.initial[None])
        self.values = values
        self.state_pub = self.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
        self.odometry_pub = self.create_publisher(Odometry, ODOMETRY_TOPIC, ODOMETRY_QOS)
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
            extra_counts=lambda: {"gaps": self.stepper.counts.gaps,
                                  "tilt_holds": self.stepper.counts.tilt_holds},
            before_command=None if lockstep else self._tick_if_due)
        self.safety = self.boundary.safety
        stepper.tilt_limit = values["tilt_limit"]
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
                               f"{describe_plant(values)}, {how}")

    # -------------------------------------------------------------------- parameters
    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        """Types, ranges (NaN included) and choices are the table's; the start must be inside;
        a MuJoCo model file only for the MuJoCo plant."""
        if changes.get("mujoco_model") and values["plant"] != "mujoco":
            return (f"mujoco_model {changes['mujoco_model']!r} is for plant:=mujoco, "
                    f"not plant:={values['plant']}")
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
            elif name == "tilt_limit":
                stepper.tilt_limit = value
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
    def _on_accepted(self, tensions: np.ndarray, msg: RawCableForces, now_ns: int) -> None:
        """A command the safety layer passed: from now on (real time) or for this step."""
        stepper = self.stepper
        checked = stepper.check(tensions)  # the plant's own check: passes after acceptance
        assert checked.tensions is not None
        if isinstance(stepper, LockstepStepper):
            if stepper.on_command(checked.tensions, msg.stamp_ns, time.monotonic()):
                self._guard()
                self._publish_step(stepper.sim_ns)
        else:
            gap = stepper.on_command(checked.tensions, now_ns, time.monotonic())
            self._guard()
            if gap:
                self.boundary.publish_diagnostics()  # a gap is reported at once

    def _guard(self) -> None:
        """After the plant moved: the workspace guard, and the tilt guard's hold (the stepper
        braked already; here it becomes a fault: one ERROR line, /diagnostics at once)."""
        self.boundary.guard(self.plant.position[0])
        guard = self.stepper.tilt_guard
        if guard.tripped:
            self.boundary.fault(guard.reason)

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
        self._guard()
        self.publish_state(now)
        self.boundary.diagnostics_due()

    def _lockstep_tick(self) -> None:
        stepper = self.stepper
        assert isinstance(stepper, LockstepStepper)
        waiting_for = stepper.sim_ns
        tick = stepper.tick(time.monotonic())
        if tick is Tick.TIMEOUT:
            self._guard()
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
        """The state at ``stamp_ns`` and, with the same stamp, its odometry. MuJoCo: the real
        cable lengths and tensions at the end effector; a point mass: the lengths to the point
        and the tensions applied."""
        plant = self.plant
        p, v = plant.observe()
        if isinstance(plant, MujocoPlant):
            lengths, tensions = plant.cable_lengths[0], plant.cable_tensions[0]
        else:
            lengths = cable_lengths(self.robot.anchors, plant.position[0])
            tensions = plant.applied[0]
        # the raw path: the state's CDR bytes written here, no message object
        self.state_pub.publish(encode_state(RawState(
            *split_stamp(stamp_ns), self.frame_id, p[0], v[0], lengths, tensions)))
        quat, omega = self._rotation()
        self.odometry_pub.publish(odometry(
            stamp_ns, self.frame_id, p[0], v[0], quat, omega,
            plant.realism.sensor_noise, plant.realism.velocity_noise))

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        """Back to the start at rest; the workspace fault is cleared, a latched e-stop is not."""
        self.stepper.reset(self.initial)  # clears a tilt hold
        self.boundary.clear_faults()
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

    def _rotation(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """MuJoCo: the end effector's orientation (w x y z) and angular velocity (world);
        a point mass has neither (None, None)."""
        if isinstance(self.plant, MujocoPlant):
            return self.plant.orientation[0], self.plant.angular_velocity[0]
        return None, None

    def _publish_markers(self) -> None:
        """The RViz markers as the Foxglove scene draws them: coloured and judged slack by the
        tensions the state reports (cdpr_ros.visualization.scene)."""
        self.marker_pub.publish(plant_markers(self.robot, self.plant, self.frame_id,
                                              self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
