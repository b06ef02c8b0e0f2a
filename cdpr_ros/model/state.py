"""The measured end-effector state a controller works from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class State:
    """Measured end-effector state (m, m/s)."""

    position: np.ndarray
    velocity: np.ndarray
