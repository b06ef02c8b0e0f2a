"""The servo bus's configuration (``config/servo_bus.yaml``): port, baud rate, drive ids and
model, torque constant, current limits, drums, Return Delay Time and the USB adapter's latency
timer, each checked against the X-series control table (:mod:`cdpr_ros.hardware.dynamixel_table`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cdpr_ros.config_file import read_yaml
from cdpr_ros.hardware.drum import DEFAULT_DRUM_RADIUS, Drum, drums_for
from cdpr_ros.hardware.dynamixel_table import (
    BAUDRATES,
    CURRENT_UNIT,
    MODELS,
    RETURN_DELAY_UNIT_US,
    DynamixelModel,
)
from cdpr_ros.paths import config_dir


@dataclass(frozen=True)
class DynamixelConfig:
    """The bus: ``port`` (serial device), ``baudrate`` (bit/s, the drives' Baud Rate(8)),
    ``ids`` (cable order), ``model`` (a key of :data:`MODELS`), ``torque_constant`` (N m/A;
    None: the model's), ``current_limit`` (A, the largest |Goal Current| sent),
    ``hold_current`` (A, the current limit of the hold; None: ``current_limit``), ``drums``
    (radius and direction per cable), ``return_delay_us`` (Return Delay Time set at open,
    None: left as it is) and ``latency_timer_ms`` (the USB adapter's latency timer, ms: a
    reply is waited for 2 x this + 2 ms + its wire time, the SDK's rule; 16 is the SDK's
    and FTDI's default)."""

    port: str
    ids: tuple[int, ...]
    current_limit: float
    model: str = "XM430-W350"
    baudrate: int = 1_000_000
    torque_constant: float | None = None
    hold_current: float | None = None
    drums: tuple[Drum, ...] | None = None
    return_delay_us: int | None = 0
    latency_timer_ms: float = 16.0

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"'port' must be a serial device path, got {self.port!r}")
        ids = tuple(self.ids)
        if not ids or any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i <= 252
                          for i in ids):
            raise ValueError(f"'ids' must be drive ids in 0..252, got {list(ids)}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"'ids' must be distinct, got {list(ids)}")
        object.__setattr__(self, "ids", ids)
        if self.model not in MODELS:
            raise ValueError(f"'model' must be one of {sorted(MODELS)}, got {self.model!r}")
        if self.baudrate not in BAUDRATES:
            raise ValueError(f"'baudrate' must be one of {list(BAUDRATES)}, got "
                             f"{self.baudrate!r}")
        kt = self.torque_constant
        if kt is not None and not (isinstance(kt, (int, float)) and math.isfinite(kt) and kt > 0):
            raise ValueError(f"'torque_constant' must be a positive number (N m/A), got {kt!r}")
        limit = MODELS[self.model].current_limit_counts * CURRENT_UNIT
        for name in ("current_limit", "hold_current"):
            value = getattr(self, name)
            if value is None and name == "hold_current":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0 < value <= limit:
                raise ValueError(f"'{name}' must be a current in (0, {limit:.3f}] A (the "
                                 f"{self.model}'s limit), got {value!r}")
        object.__setattr__(self, "drums", drums_for(len(ids), self.drums))
        delay = self.return_delay_us
        if delay is not None and (isinstance(delay, bool) or not isinstance(delay, int)
                                  or not 0 <= delay <= 508 or delay % RETURN_DELAY_UNIT_US):
            raise ValueError(f"'return_delay_us' must be an even number of us in 0..508 (or "
                             f"null), got {delay!r}")
        latency = self.latency_timer_ms
        if isinstance(latency, bool) or not isinstance(latency, (int, float)) \
                or not 0 < latency <= 1000:
            raise ValueError(f"'latency_timer_ms' must be in (0, 1000] ms, got {latency!r}")

    @property
    def dxl_model(self) -> DynamixelModel:
        return MODELS[self.model]

    @property
    def kt(self) -> float:
        """Torque constant in use (N m/A)."""
        return float(self.torque_constant or self.dxl_model.torque_constant)

    @property
    def hold_limit(self) -> float:
        return float(self.hold_current if self.hold_current is not None else self.current_limit)

    @classmethod
    def from_dict(cls, data: object) -> DynamixelConfig:
        if not isinstance(data, dict):
            raise ValueError("must be a YAML mapping")
        known = {"port", "baudrate", "model", "ids", "torque_constant", "current_limit",
                 "hold_current", "drum_radius", "directions", "return_delay_us",
                 "latency_timer_ms"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)} (known: {', '.join(sorted(known))})")
        missing = [k for k in ("port", "ids", "current_limit") if data.get(k) is None]
        if missing:
            raise ValueError(f"missing required field(s) {missing}")
        ids = data["ids"]
        if not isinstance(ids, list):
            raise ValueError(f"'ids' must be a list of drive ids, got {ids!r}")
        n = len(ids)
        radius = data.get("drum_radius", DEFAULT_DRUM_RADIUS)
        radii = radius if isinstance(radius, list) else [radius] * n
        directions = data.get("directions", [1] * n)
        if not isinstance(directions, list):
            raise ValueError(f"'directions' must be a list of +1/-1 per cable, got {directions!r}")
        if len(radii) != n or len(directions) != n:
            raise ValueError(f"'drum_radius' and 'directions' need one entry per drive ({n} ids),"
                             f" got {len(radii)} and {len(directions)}")
        drums = []
        for i, (r, d) in enumerate(zip(radii, directions, strict=True)):
            try:
                drums.append(Drum(r, d))
            except ValueError as exc:
                raise ValueError(f"cable {i + 1} ('drum_radius' / 'directions'): {exc}") from exc
        kwargs = {k: data[k] for k in ("port", "baudrate", "model", "torque_constant",
                                       "current_limit", "hold_current", "return_delay_us",
                                       "latency_timer_ms")
                  if k in data}
        return cls(ids=tuple(ids), drums=tuple(drums), **kwargs)

    @classmethod
    def load(cls, path: str | Path | None = None) -> DynamixelConfig:
        """Read a bus YAML (None: ``config/servo_bus.yaml``); errors name the file and field."""
        path = Path(path) if path is not None else config_dir() / "servo_bus.yaml"
        data = read_yaml(path, "servo bus config")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"servo bus config {path}: {exc}") from exc


def load_config(path: str | Path | None = None) -> DynamixelConfig:
    """:meth:`DynamixelConfig.load`."""
    return DynamixelConfig.load(path)
