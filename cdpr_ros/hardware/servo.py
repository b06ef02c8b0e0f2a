"""The servo-bus interface: what a hardware driver needs from the drives that wind the cables.

One :class:`ServoBus` drives ``n_drives`` servomotors, one per cable, in cable order. Units:

* drum angle: rad, the drive's own positive sense, multi-turn (not wrapped to one turn);
* drum velocity: rad/s, same sense;
* torque: N m at the drum shaft (after the gear train), same sense;
* current: A (drives that measure it);
* times: ``time.monotonic_ns()`` nanoseconds.

Cable lengths and tensions are not the bus's business: :mod:`cdpr_ros.hardware.drum` converts.

States: closed -> :meth:`ServoBus.open` (torque off, torque control selected) ->
:meth:`ServoBus.enable` (torque on, zero torque until the first :meth:`ServoBus.write_torques`)
-> :meth:`ServoBus.hold` (the drums locked where they are) <-> :meth:`ServoBus.release` (back
to torque control). Every failure is a :class:`ServoBusError` whose :attr:`ServoBusError.fault`
says what kind of failure it is, so a driver can tell a lost packet from a broken drive.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np


class Fault(enum.Enum):
    """Kind of a bus failure."""

    COMMUNICATION = "communication"  # timeout, CRC error, garbled or missing reply, port error
    HARDWARE = "hardware"  # a drive's own error flags: overheating, overload, voltage, encoder
    NOT_ENABLED = "not_enabled"  # torque commanded while torque is off
    HOLDING = "holding"  # torque commanded while the drums are held (release() first)
    NOT_OPEN = "not_open"  # used before open() or after close()
    CONFIGURATION = "configuration"  # wrong model, a setting the drive refused, bad config


class ServoBusError(Exception):
    """A bus operation failed; ``fault`` is the kind, ``drive_id`` the drive (None: the bus)."""

    def __init__(self, message: str, fault: Fault, drive_id: int | None = None) -> None:
        super().__init__(message)
        self.fault = fault
        self.drive_id = drive_id


def _frozen(values: np.ndarray | None) -> np.ndarray | None:
    if values is None:
        return None
    out = np.array(values, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ServoReading:
    """One read of every drive, in cable order (arrays of shape (n_drives,), read-only).

    ``angles`` (rad, drum angle, multi-turn), ``velocities`` (rad/s), ``torques`` (N m at the
    drum shaft, as measured: the measured current times the torque constant on a real drive),
    ``currents`` (A as measured; None where the bus has no current sensing). ``stamp_ns`` is
    ``time.monotonic_ns()`` when the bus read completed; ``sample_ns`` the best estimate of
    when the encoders were sampled (on a real bus: when the read request went out, as the
    drives sample after receiving it; simulated: the plant time the state comes from), so
    ``sample_ns <= stamp_ns``. ``faults`` are human-readable drive faults, empty when every
    drive is healthy (communication failures raise instead).
    """

    angles: np.ndarray
    velocities: np.ndarray
    torques: np.ndarray
    stamp_ns: int
    sample_ns: int = -1  # -1: same as stamp_ns
    currents: np.ndarray | None = None
    faults: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("angles", "velocities", "torques", "currents"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        n = self.angles.shape
        for name in ("velocities", "torques", "currents"):
            value = getattr(self, name)
            if value is not None and value.shape != n:
                raise ValueError(f"{name} has shape {value.shape}, angles {n}")
        if self.sample_ns < 0:
            object.__setattr__(self, "sample_ns", self.stamp_ns)
        object.__setattr__(self, "faults", tuple(self.faults))

    @property
    def healthy(self) -> bool:
        return not self.faults


class ServoBus(abc.ABC):
    """The drives of one robot behind one bus (abstract). Not thread-safe: one caller.

    Subclasses keep :attr:`is_open`, :attr:`enabled` and :attr:`holding` up to date; they are
    the state the bus last commanded (a drive's own shutdown shows in
    :attr:`ServoReading.faults`).
    """

    n_drives: int

    def __init__(self, n_drives: int) -> None:
        if n_drives < 1:
            raise ValueError(f"a servo bus needs at least one drive, got {n_drives}")
        self.n_drives = n_drives
        self.is_open = False
        self.enabled = False
        self.holding = False

    @abc.abstractmethod
    def open(self) -> None:
        """Connect, ping every drive, select torque (current) control, torque off.

        Raises :class:`ServoBusError` naming the drive and what failed.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Disconnect. Drives in torque control are held first (best effort), so a closed bus
        never leaves a stale torque command running; a held drive stays held. Idempotent."""

    @abc.abstractmethod
    def enable(self, on: bool) -> None:
        """Torque on (``True``: zero torque until the next :meth:`write_torques`; call
        :meth:`hold` to keep the end effector still instead; nothing changes while holding) or
        off (``False``: also leaves a hold, back to torque control)."""

    @abc.abstractmethod
    def write_torques(self, torques: np.ndarray) -> None:
        """Command drum torques (N m at the drum shaft, shape (n_drives,)), all drives in one
        bus transaction. Torques beyond the drive's limit are clipped to it.

        Raises ValueError for a wrong shape or a non-finite value, :class:`ServoBusError`
        (``NOT_ENABLED``, ``HOLDING``, ``COMMUNICATION``) when the command cannot be sent.
        """

    @abc.abstractmethod
    def read(self) -> ServoReading:
        """Angles, velocities and torques of all drives in one bus transaction.

        Raises :class:`ServoBusError` (``COMMUNICATION``) when a drive does not answer or its
        answer is corrupt; a drive's hardware error flags go to :attr:`ServoReading.faults`.
        """

    @abc.abstractmethod
    def hold(self) -> None:
        """Brake: lock the drums at their present angles (torque on, position held)."""

    @abc.abstractmethod
    def release(self, torques: np.ndarray | None = None) -> None:
        """Leave a hold, back to torque control with ``torques`` (N m, None: zero) applied at
        once. Passing the command that ends the hold avoids a period without torque."""

    def _check_open(self) -> None:
        if not self.is_open:
            raise ServoBusError(f"{type(self).__name__} is not open", Fault.NOT_OPEN)

    def _check_torques(self, torques: np.ndarray | None) -> np.ndarray:
        """``torques`` as a float array of shape (n_drives,) (None: zeros), or ValueError."""
        if torques is None:
            return np.zeros(self.n_drives)
        arr = np.asarray(torques, dtype=np.float64)
        if arr.shape != (self.n_drives,):
            raise ValueError(f"expected {self.n_drives} torques, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"torques must be finite, got {arr.tolist()}")
        return arr

    def _check_can_write(self) -> None:
        self._check_open()
        if self.holding:
            raise ServoBusError("the drums are held: release() before commanding torques",
                                Fault.HOLDING)
        if not self.enabled:
            raise ServoBusError("torque is off: enable(True) before commanding torques",
                                Fault.NOT_ENABLED)

    def __enter__(self) -> ServoBus:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
