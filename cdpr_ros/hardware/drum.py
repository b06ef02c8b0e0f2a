"""Drums: cable tension <-> drum torque, drum angle <-> cable length, and the calibration file.

Sign convention. Each drive turns its drum in the drive's own positive sense (the encoder's);
``direction`` = +1 when a positive rotation winds the cable in (shortens it), -1 when it pays
the cable out. So, per cable, with the drum radius ``r``:

* torque (N m, drive sense) that holds tension ``t`` (N): ``tau = direction * r * t``;
* cable length (m) at drum angle ``theta`` (rad): ``l = l0 - direction * r * (theta - theta0)``,
  where the calibration says the length is ``l0`` at the angle ``theta0``;
* length rate (m/s): ``dl/dt = -direction * r * dtheta/dt``.

The length is the straight line from the cable's exit point to the end effector (the robot
model's ``cable_lengths``); the cable between drum and exit point is a constant absorbed in
``l0``. A calibration is only as good as the drive's angle count: drives that lose their
multi-turn count at power-up (Dynamixel X-series) need a new one, or a check, after that.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from cdpr_ros.config_file import read_yaml
from cdpr_ros.model.forward_kinematics import ForwardKinematics
from cdpr_ros.model.kinematics import cable_lengths

DEFAULT_DRUM_RADIUS = 0.05
"""m, the servomotor drum of the paper's robot (REFERENCE.md)."""


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    out = float(value)
    if not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


@dataclass(frozen=True)
class Drum:
    """One cable drum: ``radius`` (m) and ``direction`` (+1: a positive turn winds the cable in)."""

    radius: float = DEFAULT_DRUM_RADIUS
    direction: int = 1

    def __post_init__(self) -> None:
        radius = _number(self.radius, "drum radius")
        if not radius > 0:
            raise ValueError(f"drum radius must be positive (m), got {self.radius}")
        if isinstance(self.direction, bool) or self.direction not in (1, -1):
            raise ValueError(f"drum direction must be +1 or -1, got {self.direction!r}")
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "direction", int(self.direction))

    def torque(self, tension: np.ndarray | float) -> np.ndarray:
        """Drum torque (N m, drive sense) that holds ``tension`` (N)."""
        return self.direction * self.radius * np.asarray(tension, dtype=np.float64)

    def tension(self, torque: np.ndarray | float) -> np.ndarray:
        """Cable tension (N) a drum ``torque`` (N m, drive sense) holds."""
        return self.direction * np.asarray(torque, dtype=np.float64) / self.radius


def drums_for(n: int, drums: Drum | Sequence[Drum] | None = None) -> tuple[Drum, ...]:
    """``n`` drums: one :class:`Drum` for all (None: the default), or one per cable."""
    if drums is None or isinstance(drums, Drum):
        return (drums or Drum(),) * n
    out = tuple(drums)
    if len(out) != n:
        raise ValueError(f"expected {n} drums, got {len(out)}")
    return out


@dataclass(frozen=True, eq=False)
class CableCalibration:
    """Per cable: the drum angle ``theta0`` (rad) at which the cable length is ``l0`` (m), and
    its drum. Arrays in cable order; see the module docstring for the sign convention.

    ``position`` (m, optional) records where the end effector was when it was calibrated.
    """

    theta0: np.ndarray
    l0: np.ndarray
    drums: tuple[Drum, ...]
    position: np.ndarray | None = None
    _signed_radius: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        theta0 = np.array(self.theta0, dtype=np.float64).reshape(-1)
        l0 = np.array(self.l0, dtype=np.float64).reshape(-1)
        drums = drums_for(len(l0), self.drums)
        if theta0.shape != l0.shape:
            raise ValueError(f"theta0 has {theta0.size} entries, l0 {l0.size}")
        if l0.size < 1:
            raise ValueError("a calibration needs at least one cable")
        for i in range(l0.size):
            if not np.isfinite(theta0[i]):
                raise ValueError(f"cables[{i}].theta0 must be finite, got {theta0[i]}")
            if not (np.isfinite(l0[i]) and l0[i] > 0):
                raise ValueError(f"cables[{i}].l0 must be a positive length (m), got {l0[i]}")
        for arr in (theta0, l0):
            arr.setflags(write=False)
        object.__setattr__(self, "theta0", theta0)
        object.__setattr__(self, "l0", l0)
        object.__setattr__(self, "drums", drums)
        if self.position is not None:
            position = np.array(self.position, dtype=np.float64).reshape(-1)
            if position.shape != (3,) or not np.all(np.isfinite(position)):
                raise ValueError(f"position must be 3 finite numbers (m), got {self.position}")
            position.setflags(write=False)
            object.__setattr__(self, "position", position)
        # r * direction per cable, the one factor every conversion uses.
        signed = np.array([d.direction * d.radius for d in drums])
        signed.setflags(write=False)
        object.__setattr__(self, "_signed_radius", signed)

    @property
    def n_cables(self) -> int:
        return int(self.l0.size)

    @property
    def signed_radius(self) -> np.ndarray:
        """``direction * radius`` per cable (m)."""
        return self._signed_radius

    def _per_cable(self, values: np.ndarray, what: str) -> np.ndarray:
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape[-1:] != (self.n_cables,):
            raise ValueError(f"expected {self.n_cables} {what} (last axis), got shape {arr.shape}")
        return arr

    def lengths(self, angles: np.ndarray) -> np.ndarray:
        """Cable lengths (m) at drum ``angles`` (rad), (..., n) -> (..., n)."""
        angles = self._per_cable(angles, "drum angles")
        return self.l0 - self.signed_radius * (angles - self.theta0)

    def angles(self, lengths: np.ndarray) -> np.ndarray:
        """Drum angles (rad) at cable ``lengths`` (m): the inverse of :meth:`lengths`."""
        lengths = self._per_cable(lengths, "cable lengths")
        return self.theta0 + (self.l0 - lengths) / self.signed_radius

    def length_rates(self, velocities: np.ndarray) -> np.ndarray:
        """Cable length rates (m/s) at drum ``velocities`` (rad/s)."""
        return -self.signed_radius * self._per_cable(velocities, "drum velocities")

    def velocities(self, length_rates: np.ndarray) -> np.ndarray:
        """Drum velocities (rad/s) at cable ``length_rates`` (m/s)."""
        return -self._per_cable(length_rates, "cable length rates") / self.signed_radius

    def torques(self, tensions: np.ndarray) -> np.ndarray:
        """Drum torques (N m, drive sense) that hold cable ``tensions`` (N)."""
        return self.signed_radius * self._per_cable(tensions, "tensions")

    def tensions(self, torques: np.ndarray) -> np.ndarray:
        """Cable tensions (N) that drum ``torques`` (N m, drive sense) hold."""
        return self._per_cable(torques, "torques") / self.signed_radius

    @classmethod
    def from_known_position(cls, anchors: np.ndarray, position: np.ndarray, angles: np.ndarray,
                            drums: Drum | Sequence[Drum] | None = None) -> CableCalibration:
        """Calibrate with the end effector at a known ``position`` (m, world frame) while the
        drums read ``angles`` (rad): ``l0`` are the geometric lengths there, ``theta0`` the
        angles."""
        anchors = np.asarray(anchors, dtype=np.float64)
        position = np.asarray(position, dtype=np.float64).reshape(3)
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        if angles.shape != (anchors.shape[0],):
            raise ValueError(f"expected {anchors.shape[0]} drum angles, got {angles.size}")
        return cls(theta0=angles, l0=cable_lengths(anchors, position),
                   drums=drums_for(anchors.shape[0], drums), position=position)

    def fit(self, anchors: np.ndarray, angles: np.ndarray,
            guess: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """The end-effector position (m) that best explains ``angles`` (least squares over the
        cable lengths), and the largest length residual there (m): a check that the measured
        lengths are consistent with the geometry (a wrong calibration leaves a residual where
        the robot has more cables than 3)."""
        anchors = np.asarray(anchors, dtype=np.float64)
        lengths = self.lengths(np.asarray(angles, dtype=np.float64).reshape(-1))
        if np.any(lengths <= 0):
            raise ValueError(f"calibrated cable lengths must be positive, got {lengths.tolist()}")
        position = ForwardKinematics(anchors).solve(lengths, guess).position
        residual = float(np.max(np.abs(cable_lengths(anchors, position) - lengths)))
        return position, residual

    def to_dict(self) -> dict:
        data: dict = {
            "cables": [
                {"theta0": float(t), "l0": float(length), "radius": d.radius,
                 "direction": d.direction}
                for t, length, d in zip(self.theta0, self.l0, self.drums, strict=True)
            ],
        }
        if self.position is not None:
            data["position"] = [float(x) for x in self.position]
        return data

    @classmethod
    def from_dict(cls, data: object) -> CableCalibration:
        if not isinstance(data, dict):
            raise ValueError("must be a mapping with 'cables'")
        unknown = set(data) - {"cables", "position"}
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)} (known: cables, position)")
        cables = data.get("cables")
        if not isinstance(cables, list) or not cables:
            raise ValueError("'cables' must be a non-empty list, one entry per cable")
        theta0, l0, drums = [], [], []
        for i, entry in enumerate(cables):
            where = f"cables[{i}]"
            if not isinstance(entry, dict):
                raise ValueError(f"{where} must be a mapping with theta0, l0, radius, direction")
            missing = [k for k in ("theta0", "l0") if k not in entry]
            if missing:
                raise ValueError(f"{where}: missing {missing}")
            unknown = set(entry) - {"theta0", "l0", "radius", "direction"}
            if unknown:
                raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
            theta0.append(_number(entry["theta0"], f"{where}.theta0"))
            l0.append(_number(entry["l0"], f"{where}.l0"))
            try:
                drums.append(Drum(entry.get("radius", DEFAULT_DRUM_RADIUS),
                                  entry.get("direction", 1)))
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from exc
        position = data.get("position")
        return cls(theta0=np.array(theta0), l0=np.array(l0), drums=tuple(drums),
                   position=None if position is None else np.asarray(position, dtype=float))

    def save(self, path: str | Path) -> Path:
        """Write the calibration YAML (atomically: a crash leaves the old file or the new)."""
        path = Path(path)
        text = ("# Cable calibration (cdpr_ros.hardware.drum): per cable the drum angle theta0\n"
                "# (rad) at which the cable length is l0 (m);\n"
                "# l = l0 - direction * radius * (theta - theta0).\n"
                + yaml.safe_dump(self.to_dict(), sort_keys=False))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path, n_cables: int | None = None) -> CableCalibration:
        """Read a calibration YAML; errors name the file (and the field)."""
        path = Path(path)
        data = read_yaml(path, "cable calibration")
        try:
            calibration = cls.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"cable calibration {path}: {exc}") from exc
        if n_cables is not None and calibration.n_cables != n_cables:
            raise ValueError(f"cable calibration {path}: has {calibration.n_cables} cables, "
                             f"the robot {n_cables}")
        return calibration
