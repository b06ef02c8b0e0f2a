"""The cable drive: a servo bus seen as cables, what ``servo_driver`` runs (no ROS here).

:class:`CableDrive` turns cable tensions (N) into drum torques (N m, ``tau = t r`` in each
drive's sense, :mod:`cdpr_ros.hardware.drum`) and the drives' encoder angles into cable
lengths (m) and length rates (m/s) through the calibration. It locates the end effector from
the lengths by forward kinematics (for the workspace guard and the calibration check; the
``state_estimator`` node does the same for the controllers), and it is the robot's brake:
:meth:`CableDrive.brake` locks the drums where they are (the bus's ``hold``), the next command
after it releases them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_ros.hardware.drum import CableCalibration
from cdpr_ros.hardware.servo import ServoBus, ServoReading
from cdpr_ros.model.forward_kinematics import ForwardKinematics
from cdpr_ros.model.robot import RobotDescription


@dataclass(frozen=True)
class CableSample:
    """One bus read as cables: the encoder sampling time (monotonic ns), lengths (m), length
    rates (m/s), the tensions the drives measure (N), and where the end effector is (m) with
    the forward kinematics' residual RMS (m)."""

    stamp_ns: int
    lengths: np.ndarray
    rates: np.ndarray
    tensions: np.ndarray
    position: np.ndarray
    residual: float
    faults: tuple[str, ...]


class CableDrive:
    """Tensions in, cable lengths out, brakes, over a :class:`ServoBus`."""

    def __init__(self, robot: RobotDescription, bus: ServoBus,
                 calibration: CableCalibration) -> None:
        if bus.n_drives != robot.n_cables:
            raise ValueError(f"the bus has {bus.n_drives} drives, the robot "
                             f"{robot.name!r} {robot.n_cables} cables")
        self.robot = robot
        self.bus = bus
        self.calibration = calibration
        self.fk = ForwardKinematics(robot.anchors)
        self.braked = True  # drums locked until the first command after enable
        self.enabled = False

    # --------------------------------------------------------------------- lifecycle
    def enable(self) -> None:
        """Torque on, drums held (locked) until the first command."""
        self.bus.enable(True)
        self.enabled = True
        self.brake()

    def disable(self) -> None:
        """Torque off (a real robot's mechanical brakes take the load)."""
        self.enabled = False
        self.bus.enable(False)

    def calibration_error(self, tolerance: float, margin: float = 0.0) -> str | None:
        """Why the measured lengths do not fit the geometry (None: they do): the forward
        kinematics must converge with residual RMS <= ``tolerance`` (m), inside the workspace
        grown by ``margin`` (m)."""
        sample = self.sample()
        if not np.isfinite(sample.residual) or sample.residual > tolerance:
            return (f"calibration check failed: measured cable lengths "
                    f"{np.round(sample.lengths, 4).tolist()} m fit no point of the robot "
                    f"(residual {sample.residual * 1e3:.2f} mm > {tolerance * 1e3:.2f} mm)")
        ws = self.robot.workspace
        p = sample.position
        if np.any(p < ws.low - margin) or np.any(p > ws.high + margin):
            return (f"calibration check failed: the lengths put the end effector at "
                    f"{np.round(p, 3).tolist()} m, outside the workspace "
                    f"{ws.low.tolist()}..{ws.high.tolist()}")
        return None

    # ------------------------------------------------------------------------- I/O
    def sample(self) -> CableSample:
        """One bus read as cables (raises the bus's ServoBusError)."""
        reading: ServoReading = self.bus.read()
        lengths = self.calibration.lengths(reading.angles)
        rates = self.calibration.length_rates(reading.velocities)
        solution = self.fk.solve(lengths)
        return CableSample(reading.sample_ns, lengths, rates,
                           self.calibration.tensions(reading.torques), solution.position,
                           float(solution.residual_rms), reading.faults)

    def command(self, tensions: np.ndarray) -> None:
        """Cable tensions (N, already accepted by the safety layer) as drum torques; releases
        the brake."""
        torques = self.calibration.torques(tensions)
        if self.braked:
            self.bus.release(torques)  # the hold ends with this command, not with zero torque
            self.braked = False
        else:
            self.bus.write_torques(torques)

    def brake(self, at: np.ndarray | None = None) -> None:
        """Lock the drums where they are (``at`` is the sim's; real drums stop where they
        are)."""
        self.braked = True  # even if the hold fails part way: release before driving again
        self.bus.hold()
