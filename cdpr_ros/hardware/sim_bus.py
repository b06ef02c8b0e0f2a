"""A simulated servo bus over the core dynamics: drums winding the cables of a simulated robot.

The plant is :class:`cdpr_ros.model.dynamics.Plant` (one robot). Cable force = drum torque /
drum radius (with the drum's direction, :mod:`cdpr_ros.hardware.drum`), clipped by the plant
to the robot's tension limits (cables only pull). The drum angles come from the true cable
lengths through the bus's own ``calibration`` (the physical truth; a driver calibrates its own
copy), quantised to ``counts_per_rev``; drum velocities from the true length rates, quantised
to ``velocity_resolution`` (the X-series unit, 0.229 rev/min, by default).

Time. The bus keeps a clock: with ``clock`` (default ``time.monotonic_ns``) every call first
integrates the plant up to now, in real time; with ``clock=None`` time only moves by
:meth:`SimulatedServoBus.advance_to` (deterministic tests). Latency is two delays:

* ``command_latency`` (s): every command (torques, enable, hold, release) takes effect that
  long after the call, zero-order hold between commands;
* ``read_latency`` (s): a read returns the state sampled that long before the call
  (``ServoReading.sample_ns``), stamped with the call's time (``stamp_ns``).

So the plant runs ``read_latency`` behind the bus clock, and a command's effect shows in a
reading ``command_latency + read_latency`` after it was written, as on a real bus.

Drive states: torque off: the drums do not turn (``free_when_disabled=False``, the default: a
high-ratio gear train is not back-driven by the load; a real one may creep) or turn freely
(no cable force); torque on: the commanded torques; hold: the end effector still where it is,
velocity zero (the brake of ``sim_node``). Fault hooks for tests:
:meth:`SimulatedServoBus.fail_next_read`, :meth:`SimulatedServoBus.fail_next_write`,
:meth:`SimulatedServoBus.set_hardware_error`.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np

from cdpr_ros.hardware.drum import CableCalibration, Drum
from cdpr_ros.hardware.servo import Fault, ServoBus, ServoBusError, ServoReading
from cdpr_ros.model.dynamics import Plant
from cdpr_ros.model.kinematics import cable_lengths, jacobian, static_tensions
from cdpr_ros.model.robot import RobotDescription, load_robot

X_SERIES_VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0
"""rad/s per count of a Dynamixel X-series Present Velocity (0.229 rev/min)."""


class SimulatedServoBus(ServoBus):
    """One drive per cable of a simulated robot (see the module docstring for the model).

    ``robot``: a description or a name/path for :func:`load_robot`; ``initial_position`` (m)
    the end effector at rest; ``calibration`` the true drum angle <-> length relation (None:
    angle 0 at the initial position, drums of the robot's ``drum_radius``, direction +1);
    ``counts_per_rev`` the encoder resolution (0: exact angles); ``velocity_resolution``
    (rad/s, 0: exact); ``command_latency`` / ``read_latency`` (s); ``physics_dt`` (s) and
    ``integration_mode`` as for the :class:`Plant`; ``clock`` in ns (None: manual time from
    ``start_ns``).
    """

    def __init__(
        self,
        robot: RobotDescription | str = "cdpr4",
        *,
        initial_position: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
        calibration: CableCalibration | None = None,
        counts_per_rev: int = 4096,
        velocity_resolution: float = X_SERIES_VELOCITY_UNIT,
        command_latency: float = 0.0,
        read_latency: float = 0.0,
        physics_dt: float = 1e-3,
        integration_mode: str = "fine",
        clock: Callable[[], int] | None = time.monotonic_ns,
        start_ns: int = 0,
        free_when_disabled: bool = False,
    ) -> None:
        self.robot = robot if isinstance(robot, RobotDescription) else load_robot(robot)
        super().__init__(self.robot.n_cables)
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) \
                or counts_per_rev < 0:
            raise ValueError(f"counts_per_rev must be an integer >= 0, got {counts_per_rev!r}")
        for name, value in (("velocity_resolution", velocity_resolution),
                            ("command_latency", command_latency),
                            ("read_latency", read_latency)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        self.counts_per_rev = counts_per_rev
        self.velocity_resolution = float(velocity_resolution)
        self.command_latency_ns = round(command_latency * 1e9)
        self.read_latency_ns = round(read_latency * 1e9)
        self.free_when_disabled = free_when_disabled
        self._clock = clock
        self._plant = Plant(self.robot, 1, integration_mode, physics_dt)
        start = np.asarray(initial_position, dtype=np.float64).reshape(3)
        self._plant.reset(start[None])
        if calibration is None:
            calibration = CableCalibration.from_known_position(
                self.robot.anchors, start, np.zeros(self.n_drives),
                Drum(self.robot.drum_radius))
        if calibration.n_cables != self.n_drives:
            raise ValueError(f"calibration has {calibration.n_cables} cables, the robot "
                             f"{self.n_drives}")
        self.calibration = calibration
        self._now_ns = clock() if clock is not None else int(start_ns)
        self._plant_ns = self._now_ns - self.read_latency_ns
        self._events: deque[tuple[int, Callable[[], None]]] = deque()
        # What the drives physically do (commands change it after command_latency).
        self._torque_on = False
        self._braked = False
        self._tensions = np.zeros(self.n_drives)  # N, commanded (before the plant's clip)
        self._shutdown = np.zeros(self.n_drives, dtype=bool)  # drives cut by a hardware error
        self._hardware_errors: dict[int, str] = {}
        self._fail_reads: list[tuple[Fault, str]] = []
        self._fail_writes: list[tuple[Fault, str]] = []

    # -- time ------------------------------------------------------------------------------

    @property
    def now_ns(self) -> int:
        """The bus clock (ns): the latest time the plant was brought up to."""
        return self._now_ns

    def advance_to(self, t_ns: int) -> None:
        """Bring the simulation up to ``t_ns`` (bus clock, ns): apply the commands that took
        effect by then, in order, and integrate the plant between them. Earlier times are
        ignored (the clock is monotonic)."""
        if t_ns <= self._now_ns:
            return
        self._now_ns = int(t_ns)
        target = self._now_ns - self.read_latency_ns
        while self._events and self._events[0][0] <= target:
            at, apply = self._events.popleft()
            self._integrate_to(at)
            apply()
        self._integrate_to(target)

    def _sync(self) -> None:
        if self._clock is not None:
            self.advance_to(self._clock())

    def _locked(self) -> bool:
        return self._braked or (not self._torque_on and not self.free_when_disabled)

    def _cable_forces(self) -> np.ndarray:
        """Tensions (N) the drums put on the cables now (before the plant's clip)."""
        if not self._torque_on:
            return np.zeros(self.n_drives)
        return np.where(self._shutdown, 0.0, self._tensions)

    def _integrate_to(self, t_ns: int) -> None:
        dt = (t_ns - self._plant_ns) * 1e-9
        if dt <= 0:
            return
        if self._locked():
            self._plant.velocity[:] = 0.0
        else:
            self._plant.step(self._cable_forces()[None], dt)
        self._plant_ns = t_ns

    def _command(self, apply: Callable[[], None]) -> None:
        """Queue a command for ``command_latency`` from now (at once when it is 0)."""
        at = self._now_ns + self.command_latency_ns
        if at <= self._plant_ns:
            apply()
        else:
            self._events.append((at, apply))

    # -- test hooks ------------------------------------------------------------------------

    def fail_next_read(self, message: str = "injected read failure (no reply)",
                       fault: Fault = Fault.COMMUNICATION, count: int = 1) -> None:
        """Make the next ``count`` reads raise :class:`ServoBusError` (``fault``)."""
        self._fail_reads += [(fault, message)] * count

    def fail_next_write(self, message: str = "injected write failure",
                        fault: Fault = Fault.COMMUNICATION, count: int = 1) -> None:
        """Make the next ``count`` commands (write_torques, enable, hold, release) raise
        :class:`ServoBusError` (``fault``) without reaching the drives."""
        self._fail_writes += [(fault, message)] * count

    def set_hardware_error(self, index: int, message: str | None) -> None:
        """Drive ``index`` (0-based, cable order) reports a hardware error ``message`` and its
        torque is cut, as a real drive's shutdown does; None clears it (a reboot)."""
        if not 0 <= index < self.n_drives:
            raise ValueError(f"drive index must be in [0, {self.n_drives}), got {index}")
        self._sync()
        if message is None:
            self._hardware_errors.pop(index, None)
            self._shutdown[index] = False
        else:
            self._hardware_errors[index] = message
            self._shutdown[index] = True

    def _maybe_fail(self, queue: list[tuple[Fault, str]], what: str) -> None:
        if queue:
            fault, message = queue.pop(0)
            raise ServoBusError(f"simulated bus: {what}: {message}", fault)

    # -- the true state (tests, benchmarks) ------------------------------------------------

    @property
    def true_position(self) -> np.ndarray:
        """End-effector position (m) at the plant's time."""
        return self._plant.position[0].copy()

    @property
    def true_velocity(self) -> np.ndarray:
        return self._plant.velocity[0].copy()

    def reset(self, position: Sequence[float] | np.ndarray) -> None:
        """Put the end effector at rest at ``position`` (m); pending commands are dropped."""
        self._sync()
        self._plant.reset(np.asarray(position, dtype=np.float64).reshape(1, 3))
        self._events.clear()

    # -- ServoBus --------------------------------------------------------------------------

    def open(self) -> None:
        self._sync()
        self._events.clear()
        self._torque_on = self._braked = False
        self._tensions = np.zeros(self.n_drives)
        self.is_open = True
        self.enabled = self.holding = False

    def close(self) -> None:
        if not self.is_open:
            return
        if self.enabled and not self.holding:
            self.hold()
        self.is_open = False

    def enable(self, on: bool) -> None:
        self._check_open()
        if on and self.holding:
            return  # torque is on already, the drums held
        self._sync()
        self._maybe_fail(self._fail_writes, "enable")

        def apply() -> None:
            self._torque_on = bool(on)
            self._braked = False
            self._tensions = np.zeros(self.n_drives)

        self._command(apply)
        self.enabled = bool(on)
        self.holding = False

    def write_torques(self, torques: np.ndarray) -> None:
        tensions = self.calibration.tensions(self._check_torques(torques))
        self._check_can_write()
        self._sync()
        self._maybe_fail(self._fail_writes, "write_torques")

        def apply() -> None:
            self._tensions = tensions

        self._command(apply)

    def hold(self) -> None:
        self._check_open()
        self._sync()
        self._maybe_fail(self._fail_writes, "hold")

        def apply() -> None:
            self._torque_on = True
            self._braked = True
            self._plant.velocity[:] = 0.0

        self._command(apply)
        self.enabled = self.holding = True

    def release(self, torques: np.ndarray | None = None) -> None:
        tensions = self.calibration.tensions(self._check_torques(torques))
        self._check_open()
        self._sync()
        self._maybe_fail(self._fail_writes, "release")

        def apply() -> None:
            self._torque_on = True
            self._braked = False
            self._tensions = tensions

        self._command(apply)
        self.enabled = True
        self.holding = False

    def read(self) -> ServoReading:
        self._check_open()
        self._sync()
        self._maybe_fail(self._fail_reads, "read")
        position = self._plant.position[0]
        lengths = cable_lengths(self.robot.anchors, position)
        angles = self._quantise(self.calibration.angles(lengths),
                                2.0 * math.pi / self.counts_per_rev if self.counts_per_rev else 0)
        rates = jacobian(self.robot.anchors, position) @ self._plant.velocity[0]
        velocities = self._quantise(self.calibration.velocities(rates), self.velocity_resolution)
        if self._braked:  # the brake carries the load: the tensions that hold the mass still
            tensions = static_tensions(self.robot, position[None])[0]
        elif self._locked():  # torque off, gear train locked: the load is on it, not measured
            tensions = np.zeros(self.n_drives)
        else:
            tensions = self._plant.clip(self._cable_forces())
        faults = tuple(f"drive {i + 1}: {message}"
                       for i, message in sorted(self._hardware_errors.items()))
        return ServoReading(angles=angles, velocities=velocities,
                            torques=self.calibration.torques(tensions), stamp_ns=self._now_ns,
                            sample_ns=self._plant_ns, faults=faults)

    @staticmethod
    def _quantise(values: np.ndarray, step: float) -> np.ndarray:
        return np.round(values / step) * step if step > 0 else values
