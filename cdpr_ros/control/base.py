"""The controller interface shared by PID, RL policies and future model-based controllers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class State:
    """Measured end-effector state (m, m/s)."""

    position: np.ndarray
    velocity: np.ndarray


@dataclass
class Setpoint:
    """Reference for the end effector (m, m/s, m/s^2)."""

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))


@runtime_checkable
class Controller(Protocol):
    """``compute`` is called once per control period of ``dt`` seconds and returns the cable
    tensions (N) to hold over that period; ``reset`` clears internal state (integrators)."""

    name: str

    def reset(self) -> None: ...

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray: ...
