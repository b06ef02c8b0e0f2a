"""``state_estimator``: the end-effector state from the measured cable lengths.

Subscribes ``cdpr/cable_states`` (sensor_msgs/JointState from the servo driver: names
``cable_0..``, position = cable length m, velocity = length rate m/s, effort = tension N, stamp
= encoder sampling time) and publishes, per accepted sample, the ``cdpr/state``
(cdpr_msgs/EndEffectorState) the controllers take from ``sim_node``: the sample's stamp, the
position by forward kinematics, the velocity from the filter of
:mod:`cdpr_ros.estimation.state_estimator`, the measured cable lengths and the tensions.

A sample with the wrong names or counts, a non-finite or negative length, a non-finite rate,
a stamp not after the previous one, or no forward-kinematics solution is dropped and counted
by reason (``rejected_<reason>``); the node keeps running. ``/diagnostics``
(``cdpr/state_estimator``, 1 Hz): STALE if no sample was accepted within
``diagnostics_window``; WARN if the residual RMS of the lengths exceeded ``residual_warn`` (the
lengths do not fit the geometry: a calibration or cable-order error), or a sample was rejected
or the filter reset within the window; else OK. Values: counts, residual RMS, solve time p99,
rate.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
from cdpr_msgs.msg import EndEffectorState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from cdpr_ros.estimation.state_estimator import (
    REJECT_REASONS,
    EstimatorConfig,
    SampleError,
    StateEstimator,
)
from cdpr_ros.model.robot import load_robot
from cdpr_ros.ros.contract import CABLE_STATES_QOS, CABLE_STATES_TOPIC, STATE_QOS, STATE_TOPIC
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.raw_cdr import (
    RawMessageError,
    RawState,
    decode_joint_state,
    encode_state,
)
from cdpr_ros.ros.runner import run_node
from cdpr_ros.ros.scheduling import SCHEDULING
from cdpr_ros.safety.status import Level, RecentWindow

_DEFAULTS = EstimatorConfig()
FILTER_PARAMETERS = ("length_noise", "rate_noise", "acceleration_noise",
                     "initial_velocity_std", "stale_after", "use_rates")
PARAMETERS = ParameterTable(
    Param("robot", "cdpr4", "robot description name or YAML path (its exit points)",
          read_only=True),
    Param("frame_id", "world", "frame of the published state", read_only=True),
    Param("length_noise", _DEFAULTS.length_noise,
          "std of each measured cable length (12-bit encoder on a 0.05 m drum: 22 um "
          "quantisation, plus calibration)", unit="m", low=1e-7, high=0.1),
    Param("rate_noise", _DEFAULTS.rate_noise, "std of each measured length rate",
          unit="m/s", low=1e-6, high=10.0),
    Param("acceleration_noise", _DEFAULTS.acceleration_noise,
          "velocity filter: sqrt of the white acceleration's spectral density (larger: less "
          "lag, more noise)", unit="m/s^1.5", low=1e-4, high=1000.0),
    Param("initial_velocity_std", _DEFAULTS.initial_velocity_std,
          "velocity uncertainty when the filter starts without length rates", unit="m/s",
          low=1e-3, high=100.0),
    Param("stale_after", _DEFAULTS.stale_after,
          "a longer gap between sample stamps resets the filter", unit="s", low=1e-3,
          high=60.0),
    Param("use_rates", _DEFAULTS.use_rates,
          "fuse the measured length rates (JointState velocity) into the velocity"),
    Param("residual_warn", 0.005, "WARN when the RMS misfit of the lengths exceeds this (an "
          "inconsistent calibration)", unit="m", low=1e-6, high=1.0),
    Param("diagnostics_window", 2.0, "diagnostics report what happened within this window",
          unit="s", low=0.1, high=60.0),
) + SCHEDULING
DIAGNOSTIC_NAME = "cdpr/state_estimator"
REASONS = ("malformed", "names", *REJECT_REASONS)
SOLVE_TIMES = 1000  # the solve time p99 is over this many last samples


def estimator_config(values: dict[str, Any]) -> EstimatorConfig:
    return replace(_DEFAULTS, **{k: values[k] for k in FILTER_PARAMETERS})


class StateEstimatorNode(Node):
    """Wires a :class:`StateEstimator` between the cable states and the state topic."""

    def __init__(self) -> None:
        super().__init__("state_estimator")
        values = PARAMETERS.declare(self)
        self.robot = load_robot(values["robot"])
        self.estimator = StateEstimator(self.robot.anchors, estimator_config(values))
        self.names = [f"cable_{i}" for i in range(self.robot.n_cables)]
        self.frame_id = values["frame_id"]
        self.residual_warn = float(values["residual_warn"])
        self.window = RecentWindow(values["diagnostics_window"])
        self.samples = 0
        self.estimates = 0
        self.rejected = dict.fromkeys(REASONS, 0)
        self.residual = float("nan")
        self.residual_max = 0.0  # since the last diagnostics
        self.solve_times: deque[float] = deque(maxlen=SOLVE_TIMES)
        self._last_report = (time.monotonic(), 0)
        self.state_pub = self.create_publisher(EndEffectorState, STATE_TOPIC, STATE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # raw: each sample's bytes read and each state's written here (cdpr_ros.ros.raw_cdr)
        self.create_subscription(JointState, CABLE_STATES_TOPIC, self._on_sample,
                                 CABLE_STATES_QOS, raw=True)
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        PARAMETERS.bind(self, validate=self._validate, apply=self._apply)
        self.get_logger().info(f"{self.robot.name}: {self.robot.n_cables} cables from "
                               f"{CABLE_STATES_TOPIC} to {STATE_TOPIC}")

    def _reject(self, reason: str, text: str) -> None:
        self.rejected[reason] += 1
        self.get_logger().warn(f"sample rejected ({reason}): {text}", throttle_duration_sec=5.0)

    def _on_sample(self, data: bytes) -> None:
        self.samples += 1
        try:
            msg = decode_joint_state(data)
        except RawMessageError as exc:
            self._reject("malformed", str(exc))
            return
        n = len(self.names)
        if msg.name and list(msg.name) != self.names:
            self._reject("names", f"expected names {self.names} (or none), got {list(msg.name)}")
            return
        if len(msg.effort) not in (0, n):
            self._reject("wrong_length", f"expected {n} tensions, got {len(msg.effort)}")
            return
        start = time.perf_counter()
        try:
            est = self.estimator.update(msg.stamp_ns, msg.position, msg.velocity)
        except SampleError as exc:
            self._reject(exc.reason, str(exc))
            return
        self.solve_times.append(time.perf_counter() - start)
        self.estimates += 1
        self.residual = est.residual_rms
        self.residual_max = max(self.residual_max, est.residual_rms)
        self.state_pub.publish(encode_state(RawState(
            msg.sec, msg.nanosec, self.frame_id, np.asarray(est.position, dtype=np.float64),
            np.asarray(est.velocity, dtype=np.float64), msg.position, msg.effort)))

    def health(self, now: float) -> tuple[Level, str, dict[str, Any]]:
        """The level, its message and the values of the report at ``now`` (monotonic s)."""
        rejected = sum(self.rejected.values())
        totals = {"estimates": self.estimates, "rejected": rejected,
                  "resets": self.estimator.resets}
        recent = self.window.update(now, totals)
        last_time, last_estimates = self._last_report
        rate = (self.estimates - last_estimates) / max(now - last_time, 1e-9)
        self._last_report = (now, self.estimates)
        residual_max, self.residual_max = self.residual_max, 0.0
        times = np.array(self.solve_times) * 1e6
        problems = []
        if residual_max > self.residual_warn:
            problems.append(f"residual {residual_max * 1e3:.2f} mm > "
                            f"{self.residual_warn * 1e3:.2f} mm: lengths inconsistent with the "
                            "geometry (calibration?)")
        if recent["rejected"] > 0:
            problems.append(f"{recent['rejected']} samples rejected recently")
        if recent["resets"] > 0:
            problems.append(f"{recent['resets']} filter resets (gaps) recently")
        if recent["estimates"] <= 0:
            level, message = Level.STALE, "no valid cable state recently"
        elif problems:
            level, message = Level.WARN, "; ".join(problems)
        else:
            level, message = Level.OK, "estimating"
        values: dict[str, Any] = {
            "samples": self.samples, "estimates": self.estimates, "rejected": rejected,
            **{f"rejected_{k}": v for k, v in self.rejected.items()},
            "resets": self.estimator.resets,
            "recent_rejected": recent["rejected"], "recent_estimates": recent["estimates"],
            "rate_hz": f"{rate:.1f}",
            "residual_rms_m": f"{self.residual:.3e}",
            "residual_rms_max_m": f"{residual_max:.3e}",
            "solve_time_p99_us": f"{np.percentile(times, 99):.1f}" if times.size else "none",
            "solve_time_max_us": f"{times.max():.1f}" if times.size else "none",
        }
        return level, message, values

    def _publish_diagnostics(self) -> None:
        level, message, values = self.health(time.monotonic())
        status = DiagnosticStatus(level=bytes([int(level)]), name=DIAGNOSTIC_NAME,
                                  message=message, hardware_id=self.robot.name)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _validate(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        try:
            estimator_config(values)
        except ValueError as exc:
            return str(exc)
        return None

    def _apply(self, changes: dict[str, Any]) -> None:
        if any(k in changes for k in FILTER_PARAMETERS):
            self.estimator.config = estimator_config(PARAMETERS.values(self))
        if "residual_warn" in changes:
            self.residual_warn = float(changes["residual_warn"])
        if "diagnostics_window" in changes:
            self.window = RecentWindow(float(changes["diagnostics_window"]))


def main(args: list[str] | None = None) -> int:
    return run_node(StateEstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
