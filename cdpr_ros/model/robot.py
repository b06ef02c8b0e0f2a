"""Robot description: geometry, mass and limits of a cable-driven parallel robot."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr_ros.config_file import read_yaml
from cdpr_ros.model.mechanics import EndEffectorBody, Mechanics, Transmission
from cdpr_ros.paths import config_dir

DEFAULT_ROBOT = "cdpr4"


@dataclass(frozen=True)
class Box:
    """Axis-aligned box, metres."""

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        low = np.asarray(self.low, dtype=np.float64).reshape(3)
        high = np.asarray(self.high, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(low)) or not np.all(np.isfinite(high)):
            raise ValueError("box bounds must be finite")
        if np.any(low >= high):
            raise ValueError(f"box min {low.tolist()} must be below max {high.tolist()}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Whether each point of ``p`` (..., 3) lies inside the box (bounds included)."""
        return np.all((p >= self.low) & (p <= self.high), axis=-1)

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.high - self.low))


# Fields a robot YAML must give: the geometry, the load and the actuator and position limits
# are what keep the real robot safe, so none of them has a default (issue #11). The rest have
# stated defaults (gravity 9.81, drum/pulley radii of the paper's servos, names).
REQUIRED_FIELDS: tuple[str, ...] = (
    "anchors", "mass", "tension_min", "tension_max", "max_speed", "workspace",
)


@dataclass(frozen=True)
class RobotDescription:
    """A point-mass CDPR: cable exit points, mass, gravity and tension limits (SI units).

    ``mass``, ``tension_min``, ``tension_max``, ``max_speed`` and ``workspace`` are required
    (keyword-only): a robot description never falls back to made-up limits.
    """

    anchors: np.ndarray
    mass: float = field(kw_only=True)
    tension_min: float = field(kw_only=True)
    tension_max: float = field(kw_only=True)
    max_speed: float = field(kw_only=True)
    workspace: Box = field(kw_only=True)
    gravity: float = 9.81
    drum_radius: float = 0.05
    pulley_radius: float = 0.025
    target_bounds: Box | None = None  # None: the workspace (target_box)
    name: str = "cdpr"
    frame_id: str = "world"
    # the end effector's body and the transmission: the MuJoCo plant's; default point mass
    mechanics: Mechanics = field(default_factory=Mechanics)

    def __post_init__(self) -> None:
        anchors = np.asarray(self.anchors, dtype=np.float64)
        if anchors.ndim != 2 or anchors.shape[1] != 3 or anchors.shape[0] < 1:
            raise ValueError(f"anchors must be a list of 3-D points, got shape {anchors.shape}")
        if not np.all(np.isfinite(anchors)):
            raise ValueError("anchors must be finite")
        anchors.setflags(write=False)
        object.__setattr__(self, "anchors", anchors)
        if not self.mass > 0:
            raise ValueError(f"mass must be positive, got {self.mass}")
        if not self.gravity >= 0:
            raise ValueError(f"gravity must be >= 0, got {self.gravity}")
        if not 0 <= self.tension_min < self.tension_max:
            raise ValueError(
                f"need 0 <= tension_min < tension_max, got {self.tension_min}, {self.tension_max}"
            )
        if not self.max_speed > 0:
            raise ValueError(f"max_speed must be positive, got {self.max_speed}")
        if not isinstance(self.workspace, Box):
            raise ValueError(f"workspace must be a Box, got {type(self.workspace).__name__}")

    @property
    def target_box(self) -> Box:
        """Where the paper's sampling draws targets: ``target_bounds``, else the workspace."""
        return self.workspace if self.target_bounds is None else self.target_bounds

    @property
    def n_cables(self) -> int:
        return int(self.anchors.shape[0])

    @property
    def gravity_vector(self) -> np.ndarray:
        return np.array([0.0, 0.0, -self.gravity])

    @classmethod
    def from_dict(cls, data: dict) -> RobotDescription:
        known = {
            "anchors", "mass", "gravity", "tension_min", "tension_max", "drum_radius",
            "pulley_radius", "max_speed", "workspace", "target_bounds", "name", "frame_id",
            "end_effector", "transmission",
        }
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown keys in robot description: {sorted(unknown)}")
        missing = [key for key in REQUIRED_FIELDS if data.get(key) is None]
        if missing:
            raise ValueError(f"missing required field(s) {missing} (required: "
                             f"{', '.join(REQUIRED_FIELDS)})")
        kwargs = dict(data)
        for key in ("workspace", "target_bounds"):
            if key in kwargs and kwargs[key] is not None:
                box = kwargs[key]
                if not isinstance(box, dict) or set(box) != {"min", "max"}:
                    raise ValueError(f"'{key}' must be a mapping with 'min' and 'max'")
                kwargs[key] = Box(box["min"], box["max"])
        for key in ("mass", "gravity", "tension_min", "tension_max", "drum_radius",
                    "pulley_radius", "max_speed"):
            if key in kwargs:
                value = kwargs[key]
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"'{key}' must be a number, got {value!r}")
                kwargs[key] = float(value)
        n_cables = len(kwargs["anchors"]) if isinstance(kwargs["anchors"], list) else 0
        end_effector = kwargs.pop("end_effector", None)
        transmission = kwargs.pop("transmission", None)
        kwargs["mechanics"] = Mechanics(
            EndEffectorBody() if end_effector is None else EndEffectorBody.from_dict(
                end_effector, n_cables),
            Transmission() if transmission is None else Transmission.from_dict(transmission))
        return cls(**kwargs)

    def to_dict(self) -> dict:
        """The YAML fields (the mechanics only where they differ from the point mass's)."""
        out = {
            "name": self.name,
            "frame_id": self.frame_id,
            "mass": self.mass,
            "gravity": self.gravity,
            "tension_min": self.tension_min,
            "tension_max": self.tension_max,
            "drum_radius": self.drum_radius,
            "pulley_radius": self.pulley_radius,
            "max_speed": self.max_speed,
            "anchors": self.anchors.tolist(),
            "workspace": {"min": self.workspace.low.tolist(), "max": self.workspace.high.tolist()},
            "target_bounds": {
                "min": self.target_box.low.tolist(),
                "max": self.target_box.high.tolist(),
            },
        }
        if not self.mechanics.end_effector.is_default:
            out["end_effector"] = self.mechanics.end_effector.to_dict()
        if not self.mechanics.transmission.is_ideal:
            out["transmission"] = self.mechanics.transmission.to_dict()
        return out


def resolve_robot_path(name_or_path: str | Path) -> Path:
    """A robot YAML from a path, or from a name in the package's ``config/robot_<name>.yaml``."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        return path
    return config_dir() / f"robot_{name_or_path}.yaml"


def load_robot(name_or_path: str | Path = DEFAULT_ROBOT) -> RobotDescription:
    """Load a robot description YAML (a path, or a name like ``cdpr4``)."""
    path = resolve_robot_path(name_or_path)
    data = read_yaml(path, "robot description")
    if not isinstance(data, dict):
        raise ValueError(f"robot description {path} must be a YAML mapping")
    try:
        return RobotDescription.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"robot description {path}: {exc}") from exc
