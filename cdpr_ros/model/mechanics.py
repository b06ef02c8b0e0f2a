"""What the point-mass model leaves out: the end effector's body and the cable transmission.

Two optional sections of a robot YAML, read by :class:`~cdpr_ros.model.robot.RobotDescription`
and used by the MuJoCo plant (:mod:`cdpr_ros.model.mujoco_model`); the paper and fine plants
ignore them. Their defaults are the paper's first approximation, so a YAML without them
describes the same robot as before::

    end_effector:               # default: a point (every cable tied to the centre of mass)
      size: [0.1, 0.1, 0.1]     # box edges, m
      inertia: [ixx, iyy, izz]  # kg m^2, principal, body axes (default: solid box of `mass`)
      attachments:              # where each cable is tied, body frame, m, cable order
        - [-0.05, -0.05, 0.05]
    transmission:               # default: ideal (massless drums, rigid cables, no pulleys)
      pulleys: true             # each cable leaves over a pulley of `pulley_radius` centred
                                # at its exit point
      drum_inertia: 1.0e-4      # kg m^2 per drum: drum_inertia / drum_radius^2 at the cable
      drum_friction: 0.0        # N, Coulomb friction at the cable
      cable_stiffness: 20000.0  # N/m of the whole cable (EA / length): pulls when stretched,
                                # carries nothing when slack
      cable_damping: 0.0        # N s/m, while taut

Under tension control a massless drum sets the cable's tension whatever the cable's stretch,
so ``cable_stiffness`` only matters with ``drum_inertia`` (and a drum with inertia needs an
elastic cable between it and the end effector): giving one without the other is an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _number(data: dict, key: str, where: str, default: float, low: float = 0.0) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = (" (YAML 1.1 reads an exponent without its sign, 2.0e4, as a string: write "
                "20000.0 or 2.0e+4)") if isinstance(value, str) else ""
        raise ValueError(f"'{where}.{key}' must be a number, got {value!r}{hint}")
    if not np.isfinite(value) or value < low:
        raise ValueError(f"'{where}.{key}' must be finite and >= {low}, got {value}")
    return float(value)


def _vector(value: Any, where: str, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64) if isinstance(value, (list, tuple)) else None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"'{where}' must be a list of 3 finite numbers, got {value!r}")
    if positive and not np.all(arr > 0):
        raise ValueError(f"'{where}' must be positive, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class EndEffectorBody:
    """The end effector as a rigid body: a box (``size`` None: a point) and where each cable
    is tied to it (body frame, origin at the centre of mass)."""

    size: np.ndarray | None = None
    inertia: np.ndarray | None = None  # None: a solid box of the robot's mass (or a point's)
    attachments: np.ndarray | None = None  # (n, 3); None: every cable at the centre

    @property
    def is_default(self) -> bool:
        return self.size is None and self.inertia is None and self.attachments is None

    @property
    def is_point(self) -> bool:
        """All cables tied to the centre of mass: the point mass of the first approximation."""
        return self.attachments is None or not np.any(self.attachments)

    def attachment_points(self, n_cables: int) -> np.ndarray:
        if self.attachments is None:
            return np.zeros((n_cables, 3))
        return np.array(self.attachments)

    def principal_inertia(self, mass: float) -> np.ndarray:
        """``inertia`` as given, else a solid box of ``mass`` (a 1 cm cube for a point)."""
        if self.inertia is not None:
            return np.array(self.inertia)
        edges = self.size if self.size is not None else np.full(3, 0.01)
        sq = edges**2
        return mass / 12.0 * np.array([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]])

    @classmethod
    def from_dict(cls, data: Any, n_cables: int) -> EndEffectorBody:
        if not isinstance(data, dict):
            raise ValueError(f"'end_effector' must be a mapping, got {data!r}")
        unknown = set(data) - {"size", "inertia", "attachments"}
        if unknown:
            raise ValueError(f"unknown keys in 'end_effector': {sorted(unknown)}")
        size = None if data.get("size") is None else _vector(data["size"], "end_effector.size",
                                                              positive=True)
        inertia = None if data.get("inertia") is None else _vector(
            data["inertia"], "end_effector.inertia", positive=True)
        attachments = None
        if data.get("attachments") is not None:
            raw = data["attachments"]
            if not isinstance(raw, list) or len(raw) != n_cables:
                raise ValueError(f"'end_effector.attachments' must list one point per cable "
                                 f"({n_cables}), got {raw!r}")
            attachments = np.array([_vector(p, f"end_effector.attachments[{i}]")
                                    for i, p in enumerate(raw)])
            if size is not None:
                outside = np.any(np.abs(attachments) > size / 2 + 1e-9, axis=1)
                if np.any(outside):
                    raise ValueError(
                        f"'end_effector.attachments' {np.flatnonzero(outside).tolist()} lie "
                        f"outside the box of size {size.tolist()}")
        return cls(size, inertia, attachments)

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        for key in ("size", "inertia", "attachments"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value.tolist()
        return out


@dataclass(frozen=True)
class Transmission:
    """From the motor to the end effector: pulleys, drum inertia and friction, cable elasticity
    (all off by default: the ideal transmission of the first approximation)."""

    pulleys: bool = False
    drum_inertia: float = 0.0
    drum_friction: float = 0.0
    cable_stiffness: float | None = None
    cable_damping: float = 0.0

    def __post_init__(self) -> None:
        if self.drum_inertia > 0 and self.cable_stiffness is None:
            raise ValueError("'transmission.drum_inertia' needs 'transmission.cable_stiffness': "
                             "a drum with inertia is joined to the end effector by an elastic "
                             "cable")
        if self.cable_stiffness is not None and self.drum_inertia == 0:
            raise ValueError("'transmission.cable_stiffness' needs 'transmission.drum_inertia' "
                             "> 0: under tension control a massless drum sets the tension "
                             "whatever the cable's stretch")
        if self.drum_friction > 0 and self.drum_inertia == 0:
            raise ValueError("'transmission.drum_friction' needs 'transmission.drum_inertia' > 0")
        if self.cable_damping > 0 and self.cable_stiffness is None:
            raise ValueError("'transmission.cable_damping' needs 'transmission.cable_stiffness'")

    @property
    def has_drums(self) -> bool:
        return self.drum_inertia > 0

    @property
    def is_ideal(self) -> bool:
        return not self.pulleys and not self.has_drums and self.cable_stiffness is None

    @classmethod
    def from_dict(cls, data: Any) -> Transmission:
        if not isinstance(data, dict):
            raise ValueError(f"'transmission' must be a mapping, got {data!r}")
        keys = {"pulleys", "drum_inertia", "drum_friction", "cable_stiffness", "cable_damping"}
        unknown = set(data) - keys
        if unknown:
            raise ValueError(f"unknown keys in 'transmission': {sorted(unknown)}")
        pulleys = data.get("pulleys", False)
        if not isinstance(pulleys, bool):
            raise ValueError(f"'transmission.pulleys' must be true or false, got {pulleys!r}")
        stiffness = data.get("cable_stiffness")
        return cls(
            pulleys=pulleys,
            drum_inertia=_number(data, "drum_inertia", "transmission", 0.0),
            drum_friction=_number(data, "drum_friction", "transmission", 0.0),
            cable_stiffness=None if stiffness is None else _number(
                data, "cable_stiffness", "transmission", 0.0, low=1e-9),
            cable_damping=_number(data, "cable_damping", "transmission", 0.0),
        )

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"pulleys": self.pulleys, "drum_inertia": self.drum_inertia,
                               "drum_friction": self.drum_friction,
                               "cable_damping": self.cable_damping}
        if self.cable_stiffness is not None:
            out["cable_stiffness"] = self.cable_stiffness
        return out


@dataclass(frozen=True)
class Mechanics:
    """The end effector's body and the transmission (defaults: the point-mass model)."""

    end_effector: EndEffectorBody = field(default_factory=EndEffectorBody)
    transmission: Transmission = field(default_factory=Transmission)

    @property
    def is_point_mass(self) -> bool:
        return self.end_effector.is_point and self.transmission.is_ideal
