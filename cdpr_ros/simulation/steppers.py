"""The simulated robot's command handling and its two stepping modes, over a plant (a point
mass's :class:`~cdpr_ros.model.dynamics.Plant` or a :class:`MujocoPlant`).

No clock is read here: the caller passes the times in (ROS clock nanoseconds for the plant's
time line, monotonic wall seconds for arrival gaps and waiting).

* :class:`RealTimeStepper`: the plant is integrated up to ``now`` whenever a command arrives
  (so each command acts from its arrival, zero-order hold) and on every state tick; braked
  (held still) until the first command if asked; commands further apart than 1.5 x the
  expected period count as a gap.
* :class:`LockstepStepper`: the simulation time advances exactly one step when the command for
  the current stamp arrives, or when no command came within the timeout (the held command is
  reused and a gap counted); until the first step it asks again for the first state.

Both can be braked (:meth:`_Stepper.brake`): the safety layer's hold. Cable lengths locked:
the end effector stays where it is, velocity zeroed; time goes on. The next command applied
releases the brakes, unless the tilt guard holds.

Tilt guard (:mod:`cdpr_ros.safety.tilt`, a plant with a body: MuJoCo): with ``tilt_limit``
(rad, 0 = off) set, a step of the plant runs in slices of at most ``tilt_check_period``
(whole MuJoCo steps, so the path is the unsliced one bit for bit where the plant sets nothing
between its steps) and the tilt predicted one check ahead is checked after each; a trip brakes
at once, counts ``tilt_holds`` and latches (commands no longer release the brakes) until
:meth:`_Stepper.reset`. A point-mass plant has no tilt: nothing is sliced or checked. With a
``delay_steps`` realism (which counts plant steps) the check runs once per step instead; with
``actuation_noise`` the noise is drawn per slice.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from cdpr_ros.model.dynamics import sub_steps
from cdpr_ros.model.mujoco_plant import MujocoPlant
from cdpr_ros.model.plants import AnyPlant
from cdpr_ros.safety.tilt import TiltGuard, tilt_speed

GAP_FACTOR = 1.5
"""Real time: a gap is a command arriving more than this many expected periods after the last."""

REPEAT_FIRST_STATE_S = 0.5
"""Lockstep, before the first step: the first state is said again this often (wall s)."""

TILT_CHECK_PERIOD = 0.004
"""Tilt guard: checked at least this often (s of simulated time, or every MuJoCo step if
those are longer); the overshoot bound grows with its square (cdpr_ros.safety.tilt)."""


@dataclass
class Counts:
    """What the simulator has seen of its commands (diagnostics)."""

    commands: int = 0  # accepted (clipped ones included)
    rejected: int = 0  # wrong length or not finite
    clipped: int = 0  # accepted after clipping to the tension limits
    gaps: int = 0  # control periods without a fresh command
    tilt_holds: int = 0  # tilt guard trips (each a hold until a reset)


class Checked(NamedTuple):
    """A checked command: the tensions to hold (None: rejected) and whether they were clipped."""

    tensions: np.ndarray | None
    clipped: bool


class GapCounter:
    """Real time: counts commands that arrive more than :data:`GAP_FACTOR` expected periods
    after the one before (``expected_period`` s, 0 = off)."""

    def __init__(self, expected_period: float = 0.0) -> None:
        self.expected_period = expected_period
        self.gaps = 0
        self._last: float | None = None

    def arrival(self, wall_s: float) -> bool:
        """A command arrived at ``wall_s``; True if it ends a gap."""
        period = self.expected_period
        gap = period > 0 and self._last is not None and wall_s - self._last > GAP_FACTOR * period
        self.gaps += int(gap)
        self._last = wall_s
        return gap


def _power_of_two_slices(n_sub: int, most: int) -> list[int]:
    """``n_sub`` MuJoCo steps as slices of ``most`` (a power of 2) steps, the rest in
    descending powers of 2: a slice of ``h * count`` s is then ``count`` steps of exactly ``h``
    (scaling by a power of 2 is exact in floating point)."""
    full, rest = divmod(n_sub, most)
    slices = [most] * full
    bit = most
    while rest:
        bit >>= 1
        if rest & bit:
            slices.append(bit)
            rest -= bit
    return slices


class _Stepper:
    """What both modes share: the plant, the held command, the counters and the tilt guard."""

    def __init__(self, plant: AnyPlant) -> None:
        self.plant = plant
        self.counts = Counts()
        self.command = np.zeros(plant.robot.n_cables)
        self.braked = False
        self.tilt_guard = TiltGuard()  # off until tilt_limit is set
        self.tilt_check_period = TILT_CHECK_PERIOD

    @property
    def tilt_limit(self) -> float:
        """Brake when the end effector's tilt (predicted one check ahead) reaches this, rad;
        0 = off. A trip stays until :meth:`reset`, whatever the limit is set to meanwhile."""
        return self.tilt_guard.limit

    @tilt_limit.setter
    def tilt_limit(self, limit: float) -> None:
        TiltGuard.validate(limit, self.tilt_guard.horizon)
        self.tilt_guard.limit = float(limit)

    @property
    def tilt_horizon(self) -> float:
        """How far ahead (s) the tilt is predicted: at least one check interval (0 = that)."""
        return self.tilt_guard.horizon

    @tilt_horizon.setter
    def tilt_horizon(self, horizon: float) -> None:
        TiltGuard.validate(self.tilt_guard.limit, horizon)
        self.tilt_guard.horizon = float(horizon)

    @property
    def tilt_check_interval(self) -> float:
        """The longest simulated time between two tilt checks (s)."""
        return max(self.tilt_check_period, self.plant.physics_dt)

    def _step(self, dt: float) -> None:
        """The held command for ``dt`` s; with the tilt guard on, checked slice by slice (a trip
        brakes: the rest of ``dt`` is held)."""
        plant, tensions = self.plant, self.command[None]
        if not (self.tilt_guard.enabled and isinstance(plant, MujocoPlant)):
            plant.step(tensions, dt)
            return
        if plant.realism.delay_steps:  # the delay counts plant steps: one step, one check
            plant.step(tensions, dt)
            self._check_tilt(plant, max(dt, self.tilt_check_interval))
            return
        n_sub = sub_steps(dt, plant.physics_dt)
        h = dt / n_sub  # each MuJoCo step's length, as the plant would take it for dt
        most = 1 << (max(1, math.floor(self.tilt_check_period / h + 1e-9)).bit_length() - 1)
        for count in _power_of_two_slices(n_sub, most):
            plant.step(tensions, h * count)  # count a power of 2: h * count / count == h
            if self._check_tilt(plant, self.tilt_check_interval):
                return

    def _check_tilt(self, plant: MujocoPlant, interval: float) -> bool:
        """The tilt guard on the state now (the next check ``interval`` s away); True if it
        holds. A new trip brakes and is counted."""
        guard = self.tilt_guard
        was = guard.tripped
        held = guard.check(float(plant.tilt[0]),
                           tilt_speed(plant.orientation[0], plant.angular_velocity[0]), interval)
        if held and not was:
            self.counts.tilt_holds += 1
            self.brake()
        return held

    def brake(self, at: np.ndarray | None = None) -> None:
        """Hold the end effector still (at ``at`` if given, else where it is)."""
        if at is not None:
            self.plant.position[0] = at
        hold = getattr(self.plant, "hold", None)
        if hold is not None:  # MuJoCo: angular and drum velocities too
            hold()
        else:
            self.plant.velocity[:] = 0.0
        self.braked = True

    def check(self, tensions: ArrayLike) -> Checked:
        """Reject a command of the wrong length or with a non-finite value; clip the rest."""
        arr = np.asarray(tensions, dtype=np.float64)
        if arr.shape != (self.plant.robot.n_cables,) or not np.all(np.isfinite(arr)):
            self.counts.rejected += 1
            return Checked(None, False)
        clipped = self.plant.clip(arr)
        was_clipped = bool(np.any(clipped != arr))
        self.counts.clipped += int(was_clipped)
        self.counts.commands += 1
        return Checked(clipped, was_clipped)

    def reset(self, position: np.ndarray) -> None:
        """Put the end effector at ``position`` at rest, with no command held."""
        self.plant.reset(np.asarray(position, dtype=np.float64)[None])
        self.command = np.zeros(self.plant.robot.n_cables)
        self.braked = False
        self.tilt_guard.clear()


class RealTimeStepper(_Stepper):
    """Real time: integrate to now, braked until the first command, arrival gaps counted.

    ``expected_command_period`` (s, 0 = off) is the period the commands should come at.
    """

    def __init__(self, plant: AnyPlant, now_ns: int, hold_until_first_command: bool = True,
                 expected_command_period: float = 0.0) -> None:
        super().__init__(plant)
        self.hold = hold_until_first_command
        self.braked = hold_until_first_command
        self.arrivals = GapCounter(expected_command_period)
        self.last_ns = now_ns

    @property
    def expected_command_period(self) -> float:
        return self.arrivals.expected_period

    @expected_command_period.setter
    def expected_command_period(self, period: float) -> None:
        self.arrivals.expected_period = period

    def integrate_to(self, now_ns: int) -> None:
        """Hold the command (or the brakes) from the last time up to ``now_ns``."""
        dt = (now_ns - self.last_ns) * 1e-9
        if dt > 0:
            if not self.braked:
                self._step(dt)
            self.last_ns = now_ns

    def on_command(self, tensions: np.ndarray, now_ns: int, wall_s: float) -> bool:
        """A checked command arrived at ``now_ns`` (clock) / ``wall_s``; True if it ends a gap."""
        gap = self.arrivals.arrival(wall_s)
        self.counts.gaps += int(gap)
        self.integrate_to(now_ns)
        self.command = tensions
        self.braked = self.tilt_guard.tripped
        return gap

    def reset(self, position: np.ndarray) -> None:
        super().reset(position)
        self.braked = self.hold


class Tick(enum.Enum):
    """What a lockstep tick did."""

    NOTHING = enum.auto()
    REPEAT = enum.auto()  # not started: say the first state again
    TIMEOUT = enum.auto()  # no command in time: stepped with the held one, a gap counted


class LockstepStepper(_Stepper):
    """Lockstep: one ``step_ns`` per command for the current stamp, or per ``timeout`` (wall s).

    The simulation time ``sim_ns`` starts at 0. Before the first step nobody may be listening
    yet, so instead of timing out the first state is said again every
    :data:`REPEAT_FIRST_STATE_S`.
    """

    def __init__(self, plant: AnyPlant, step_ns: int, timeout: float, wall_s: float) -> None:
        super().__init__(plant)
        self.step_ns = step_ns
        self.timeout = timeout
        self.sim_ns = 0
        self.started = False
        self._waiting_since = wall_s

    def _advance(self, wall_s: float) -> None:
        if not self.braked:
            self._step(self.step_ns * 1e-9)
        self.sim_ns += self.step_ns
        self.started = True
        self._waiting_since = wall_s

    def on_command(self, tensions: np.ndarray, stamp_ns: int, wall_s: float) -> bool:
        """A checked command for ``stamp_ns``; True if it was for now and the time advanced."""
        if stamp_ns != self.sim_ns:
            return False
        self.command = tensions
        self.braked = self.tilt_guard.tripped
        self._advance(wall_s)
        return True

    def tick(self, wall_s: float) -> Tick:
        """Check the wait at ``wall_s``: repeat the first state or step with the held command."""
        waited = wall_s - self._waiting_since
        if not self.started:
            if waited > REPEAT_FIRST_STATE_S:
                self._waiting_since = wall_s
                return Tick.REPEAT
            return Tick.NOTHING
        if waited > self.timeout:
            self.counts.gaps += 1
            self._advance(wall_s)
            return Tick.TIMEOUT
        return Tick.NOTHING
