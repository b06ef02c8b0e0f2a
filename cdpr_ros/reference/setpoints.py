"""Setpoints as a controller receives them: carried to the state's stamp, held, paired by stamp.

A :class:`SetpointTracker` answers "what does the controller aim at for the state of this
stamp": the newest setpoint carried forward (or back) to that stamp by its velocity and
acceleration, a waypoint or final setpoint as it is, or, until the first setpoint arrives, the
position the robot was first seen at. A :class:`StampPairing` keeps setpoints by stamp for
lockstep runs, so each new state stamp is paired once with the setpoint of the same stamp.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CARRY_LIMIT_S = 1.0  # a setpoint further than this from the state's stamp is used as it is
PAIRING_CAPACITY = 1000  # setpoints a StampPairing keeps (the oldest received is dropped)


@dataclass
class Setpoint:
    """Reference for the end effector (m, m/s, m/s^2)."""

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class StampedSetpoint:
    """A received setpoint: the reference at ``stamp_ns`` (m, m/s, m/s^2).

    ``final``: the trajectory has ended and holds this point (never carried in time).
    """

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    final: bool = False

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.velocity))
                    and np.all(np.isfinite(self.acceleration)))

    def at(self, stamp_ns: int) -> Setpoint:
        """The reference carried to ``stamp_ns`` (second order, within ``CARRY_LIMIT_S``).

        Setpoints are samples of a smooth reference with its derivatives, so the controller
        never chases a reference one publication period old. Waypoint and hold setpoints have
        zero derivatives and come out as they are; so does a final one, and one whose stamp is
        equal to ``stamp_ns`` or more than ``CARRY_LIMIT_S`` away from it.
        """
        p, v, a = self.position, self.velocity, self.acceleration
        if not self.final:
            lag = (stamp_ns - self.stamp_ns) * 1e-9
            if 0.0 < abs(lag) <= CARRY_LIMIT_S:
                p = p + v * lag + 0.5 * a * lag * lag
                v = v + a * lag
        return Setpoint(p, v, a)


class SetpointTracker:
    """The reference for the state in use: the newest setpoint, or the first position seen."""

    def __init__(self) -> None:
        self.newest: StampedSetpoint | None = None
        self.hold: Setpoint | None = None

    def observe(self, position: np.ndarray) -> None:
        """A (finite) state arrived: until a setpoint arrives, hold where the robot first was."""
        if self.hold is None:
            self.hold = Setpoint(np.asarray(position, dtype=np.float64))

    def receive(self, setpoint: StampedSetpoint) -> None:
        self.newest = setpoint

    def current(self, stamp_ns: int) -> Setpoint:
        """The reference at the stamp of the state in use (call after :meth:`observe`)."""
        if self.newest is None:
            if self.hold is None:
                raise RuntimeError("no state observed yet: nothing to hold")
            return self.hold
        return self.newest.at(stamp_ns)


class StampPairing:
    """Lockstep: setpoints kept by stamp (``capacity`` at most, the oldest received dropped);
    each state stamp newer than the last one used is paired once with the setpoint of that
    same stamp, whichever of the two arrives first."""

    def __init__(self, capacity: int = PAIRING_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.by_stamp: dict[int, StampedSetpoint] = {}
        self.last_used = -1

    def add(self, setpoint: StampedSetpoint) -> None:
        self.by_stamp[setpoint.stamp_ns] = setpoint
        if len(self.by_stamp) > self.capacity:
            del self.by_stamp[next(iter(self.by_stamp))]  # the oldest received

    def pair(self, state_stamp_ns: int | None) -> StampedSetpoint | None:
        """The setpoint for a state of this stamp if there is one and the stamp is new (it is
        then used: the same stamp is not paired again), else None."""
        if state_stamp_ns is None or state_stamp_ns <= self.last_used:
            return None
        setpoint = self.by_stamp.get(state_stamp_ns)
        if setpoint is not None:
            self.last_used = state_stamp_ns
        return setpoint
