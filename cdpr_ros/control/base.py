"""The controller interface shared by PID, RL policies and future model-based controllers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from cdpr_ros.model.state import State
from cdpr_ros.reference.setpoints import Setpoint

__all__ = ["Controller", "Setpoint", "State"]


@runtime_checkable
class Controller(Protocol):
    """``compute`` is called once per control period of ``dt`` seconds and returns the cable
    tensions (N) to hold over that period; ``reset`` clears internal state (integrators)."""

    name: str

    def reset(self) -> None: ...

    def compute(self, state: State, setpoint: Setpoint, dt: float) -> np.ndarray: ...
