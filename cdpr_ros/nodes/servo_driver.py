"""``servo_driver``: the real robot's boundary, a managed (lifecycle) node over a servo bus.

It stands where ``sim_node`` stands, with the same command topic, safety parameters and
behaviour (:class:`~cdpr_ros.ros.robot_boundary.RobotBoundary`: acceptance, watchdog, e-stop,
workspace guard, diagnostics), but it measures drum angles, not the end effector: it publishes
cable lengths on ``cdpr/cable_states`` (``sensor_msgs/JointState``, the encoder sampling time in
the stamp) and ``state_estimator`` turns them into the ``cdpr/state`` the controllers use.

Lifecycle, as a ros2_control hardware component: ``configure`` opens the bus (``bus``: ``sim``,
the simulated bus over the core dynamics, or ``dynamixel``, the real one from ``bus_config``),
reads the drives and loads the calibration (``calibration_file``; '' = calibrate at
``initial_position``, the sim's start or a known homing pose); ``activate`` checks the
calibration (the measured lengths must fit one point of the workspace), enables torque with the
drums held, and starts the loop at ``state_rate``; ``deactivate`` brakes; ``cleanup`` closes
the bus. Transitions come from the ``lifecycle_msgs`` services (``~/change_state``) or, with
``autostart``, configure and activate at start-up. A bus error (timeout, CRC, a drive's
hardware-error flag) is a fault: the drums hold, one log line, ``/diagnostics`` ERROR, until
``~/reset_estop`` and a healthy read.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.timer import Timer
from sensor_msgs.msg import JointState

from cdpr_ros.control.loop_stats import LoopStats
from cdpr_ros.hardware.drive import CableDrive, CableSample
from cdpr_ros.hardware.drum import CableCalibration, Drum
from cdpr_ros.hardware.servo import ServoBus, ServoBusError
from cdpr_ros.model.robot import load_robot
from cdpr_ros.ros import robot_boundary
from cdpr_ros.ros.contract import CABLE_STATES_QOS, CABLE_STATES_TOPIC
from cdpr_ros.ros.params import Param, ParameterTable, finite_vector, period_of
from cdpr_ros.ros.raw_cdr import RawCableForces, RawJointState, encode_joint_state, split_stamp
from cdpr_ros.ros.robot_boundary import RobotBoundary
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING
from cdpr_ros.simulation.steppers import GapCounter

BUSES = ("sim", "dynamixel")

PARAMETERS = ParameterTable(
    Param("robot", "cdpr4", "robot description name or YAML path", read_only=True),
    Param("bus", "sim", "sim: the simulated bus over the core dynamics; dynamixel: the real "
          "bus from bus_config", choices=BUSES, read_only=True),
    Param("bus_config", "", "servo bus YAML ('' = the package's config/servo_bus.yaml)",
          read_only=True),
    Param("calibration_file", "", "drum calibration YAML ('' = calibrate at initial_position "
          "on configure)", read_only=True),
    Param("initial_position", [0.0, 0.0, 1.0], "where the end effector is at configure: the "
          "calibration pose (and the simulated bus's start)", unit="m", read_only=True),
    Param("calibration_tolerance", 0.005, "activate only if the measured lengths fit a point "
          "of the workspace within this residual RMS", unit="m", low=1e-6, high=0.1),
    Param("state_rate", 100.0, "bus read and cable_states rate", unit="Hz", low=1.0,
          high=2000.0, read_only=True),
    Param("autostart", False, "configure and activate at start-up (else wait for "
          "~/change_state)", read_only=True),
    Param("sim_latency", 0.0, "simulated bus: a command acts this late, a read is this old",
          unit="s", low=0.0, high=0.1, read_only=True),
    Param("sim_encoder_counts", 4096, "simulated bus: encoder counts per drum revolution",
          low=16, high=1 << 24, read_only=True),
) + robot_boundary.PARAMETERS + SCHEDULING


class _SafeBrakes:
    """The drive's brake for the boundary: a bus that fails while braking is a fault, not a
    crash of the node."""

    def __init__(self, node: ServoDriverNode) -> None:
        self.node = node

    @property
    def braked(self) -> bool:
        return self.node.drive is None or self.node.drive.braked

    def brake(self, at: np.ndarray | None = None) -> None:
        drive = self.node.drive
        if drive is None:
            return
        try:
            drive.brake(at)
        except ServoBusError as exc:
            self.node.get_logger().error(f"servo bus: brake failed: {exc}",
                                         throttle_duration_sec=1.0)


class ServoDriverNode(LifecycleNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("servo_driver", **kwargs)
        self.values = PARAMETERS.declare(self, validate=self._validate)
        try:
            self.robot = load_robot(self.values["robot"])
        except (OSError, ValueError) as exc:
            raise ValueError(f"robot: {exc}") from exc
        PARAMETERS.bind(self, apply=self._apply)
        self.bus: ServoBus | None = None
        self.drive: CableDrive | None = None
        self.boundary: RobotBoundary | None = None
        self.timer: Timer | None = None
        self.last: CableSample | None = None
        self.arrivals = GapCounter(self.values["expected_command_period"])
        # the read loop at state_rate and the command writes: where the driver's time goes
        self.read_stats = LoopStats(1.0 / self.values["state_rate"])
        self.write_stats = LoopStats(0.1, count_missed=False)
        # per command: its stamp (the encoder sampling time of its state) to its write's end
        self.round_trip_stats = LoopStats(0.1, count_missed=False)
        self.counts = {"gaps": 0, "bus_errors": 0, "reads": 0, "inactive_commands": 0}
        self.active = False
        self.cable_pub: Any = None
        self.names = [f"cable_{i}" for i in range(self.robot.n_cables)]
        if self.values["autostart"]:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise RuntimeError("autostart: configure failed (see the log above)")
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise RuntimeError("autostart: activate failed (see the log above)")

    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if "initial_position" in changes:
            try:
                finite_vector(changes["initial_position"], 3, "initial_position")
            except (TypeError, ValueError) as exc:
                return str(exc)
        return None

    def _apply(self, changes: dict[str, Any]) -> None:
        self.values.update(changes)
        self.arrivals.expected_period = self.values["expected_command_period"]
        if self.boundary is not None:
            self.boundary.apply_parameters(changes)

    # ------------------------------------------------------------------- the bus
    def _make_bus(self) -> ServoBus:
        values = self.values
        if values["bus"] == "sim":
            from cdpr_ros.hardware.sim_bus import SimulatedServoBus

            return SimulatedServoBus(
                self.robot, initial_position=values["initial_position"],
                counts_per_rev=values["sim_encoder_counts"],
                command_latency=values["sim_latency"], read_latency=values["sim_latency"])
        from cdpr_ros.hardware.dynamixel_bus import DynamixelBus
        from cdpr_ros.hardware.dynamixel_config import DynamixelConfig

        config = DynamixelConfig.load(values["bus_config"] or None)
        if len(config.ids) != self.robot.n_cables:
            raise ValueError(f"bus_config: {len(config.ids)} drive ids for "
                             f"{self.robot.n_cables} cables")
        return DynamixelBus(config)

    def _calibration(self, bus: ServoBus) -> CableCalibration:
        """From ``calibration_file``, or at ``initial_position`` with the drums read now."""
        path = self.values["calibration_file"]
        if path:
            return CableCalibration.load(Path(path), self.robot.n_cables)
        position = np.asarray(self.values["initial_position"], dtype=np.float64)
        drums = getattr(getattr(bus, "config", None), "drums", None)
        return CableCalibration.from_known_position(
            self.robot.anchors, position, bus.read().angles,
            drums if drums is not None else Drum(self.robot.drum_radius))

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            bus = self._make_bus()
            bus.open()
        except (ServoBusError, OSError, ValueError) as exc:
            self.get_logger().error(f"configure: {exc}")
            return TransitionCallbackReturn.FAILURE
        try:
            calibration = self._calibration(bus)
            drive = CableDrive(self.robot, bus, calibration)
        except (ServoBusError, OSError, ValueError) as exc:
            self.get_logger().error(f"configure: {exc}")
            bus.close()
            return TransitionCallbackReturn.FAILURE
        self.bus, self.drive = bus, drive
        self.cable_pub = self.create_lifecycle_publisher(JointState, CABLE_STATES_TOPIC,
                                                         CABLE_STATES_QOS)
        self.boundary = RobotBoundary(
            self, self.robot, self.values, _SafeBrakes(self), self._on_accepted,
            status_name="cdpr/servo_driver", extra_counts=lambda: dict(self.counts),
            extra_values=self._diagnostic_values)
        self.get_logger().info(f"configured: {self.values['bus']} bus, "
                               f"{self.robot.n_cables} drives")
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.drive is not None and self.boundary is not None
        try:
            error = self.drive.calibration_error(self.values["calibration_tolerance"],
                                                 self.values["workspace_margin"])
            if error is None:
                self.drive.enable()
        except ServoBusError as exc:
            error = f"servo bus: {exc}"
        if error is not None:
            self.get_logger().error(f"activate: {error}")
            return TransitionCallbackReturn.FAILURE
        self.boundary.clear_faults()
        self.boundary.safety.watchdog.disarm()
        self.active = True
        self.timer = self.create_timer(period_of(self.values["state_rate"]), self._tick)
        self.get_logger().info("active: torque on, drums held until the first command")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._stop_timer()
        if self.boundary is not None:
            self.boundary.brakes.brake()
        self.get_logger().info("inactive: drums held")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error("error: holding and closing the bus")
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _stop_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None

    def _release(self) -> None:
        """Brake, torque off, close the bus, drop the boundary (cleanup, shutdown, error)."""
        self.active = False
        self._stop_timer()
        if self.drive is not None:
            try:
                self.drive.brake()
                self.drive.disable()
            except ServoBusError as exc:
                self.get_logger().error(f"servo bus: {exc}")
        if self.bus is not None:
            self.bus.close()
        if self.boundary is not None:
            self.boundary.destroy()
        if self.cable_pub is not None:
            self.destroy_lifecycle_publisher(self.cable_pub)
        self.bus = self.drive = self.boundary = self.cable_pub = None

    def close(self) -> None:
        """At exit (the runner): drums held and torque off before the process ends."""
        self._release()

    # ------------------------------------------------------------------------ loop
    def _on_accepted(self, tensions: np.ndarray, msg: RawCableForces, now_ns: int) -> None:
        if not self.active or self.drive is None:
            self.counts["inactive_commands"] += 1
            return
        start = time.monotonic()
        gap = self.arrivals.arrival(start)
        self.counts["gaps"] += int(gap)
        t0 = time.perf_counter()
        try:
            self.drive.command(tensions)
        except ServoBusError as exc:
            self._bus_fault(exc)
            return
        self.write_stats.record(start, time.perf_counter() - t0)
        self.round_trip_stats.record(start, 1e-9 * (self.get_clock().now().nanoseconds
                                                    - msg.stamp_ns))
        if self.last is not None:
            assert self.boundary is not None
            self.boundary.guard(self.last.position)
        if gap:
            assert self.boundary is not None
            self.boundary.publish_diagnostics()  # a gap is reported at once

    def _bus_fault(self, exc: ServoBusError | str) -> None:
        """A failed transaction (counted each time) or a drive's fault flags (counted once
        while they stand): the boundary holds and reports."""
        assert self.boundary is not None
        text = f"servo bus: {exc}"
        if isinstance(exc, ServoBusError) or text not in self.boundary.faults_extra:
            self.counts["bus_errors"] += 1  # before the report the fault makes at once
        self.boundary.fault(text)

    def _tick(self) -> None:
        drive, boundary = self.drive, self.boundary
        if drive is None or boundary is None:
            return
        start, t0 = time.monotonic(), time.perf_counter()
        try:
            sample = drive.sample()
        except ServoBusError as exc:
            self._bus_fault(exc)
            boundary.diagnostics_due()
            return
        self.read_stats.record(start, time.perf_counter() - t0)
        self.counts["reads"] += 1
        self.last = sample
        if sample.faults:
            self._bus_fault("; ".join(sample.faults))
        if boundary.tick():
            boundary.report_events()
        boundary.guard(sample.position)
        self._publish(sample)
        boundary.diagnostics_due()

    def _publish(self, sample: CableSample) -> None:
        lag_ns = time.monotonic_ns() - sample.stamp_ns  # the sampling time on the ROS clock
        # raw: the sample's CDR bytes written here (cdpr_ros.ros.raw_cdr), no message object
        self.cable_pub.publish(encode_joint_state(RawJointState(
            *split_stamp(self.get_clock().now().nanoseconds - lag_ns), "", tuple(self.names),
            sample.lengths, sample.rates, sample.tensions)))

    def _diagnostic_values(self) -> dict[str, Any]:
        now = time.monotonic()
        read, write = self.read_stats.report(now), self.write_stats.report(now)
        round_trip = self.round_trip_stats.report(now)
        out: dict[str, Any] = {
            "lifecycle": "active" if self.active else "inactive", "bus": self.values["bus"],
            "read_rate_hz": f"{read.achieved_rate:.1f}",
            "read_p50_ms": f"{read.compute_p50 * 1e3:.3f}",
            "read_p99_ms": f"{read.compute_p99 * 1e3:.3f}",
            "missed_reads": read.missed_periods,
            "write_p50_ms": f"{write.compute_p50 * 1e3:.3f}",
            "write_p99_ms": f"{write.compute_p99 * 1e3:.3f}",
            "round_trip_p50_ms": f"{round_trip.compute_p50 * 1e3:.3f}",
            "round_trip_p99_ms": f"{round_trip.compute_p99 * 1e3:.3f}"}
        if self.last is not None:
            out.update(fk_residual_mm=f"{self.last.residual * 1e3:.3f}",
                       position=np.round(self.last.position, 4).tolist())
        return out


def main(args: list[str] | None = None) -> int:
    return run_node(ServoDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
