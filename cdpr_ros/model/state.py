"""The measured end-effector state a controller works from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class State:
    """Measured end-effector state (m, m/s); a rigid end effector's ``orientation``
    (quaternion w, x, y, z, body to world) and ``angular_velocity`` (rad/s, world frame) where
    they are measured (None: not measured; the point-mass controllers never read them)."""

    position: np.ndarray
    velocity: np.ndarray
    orientation: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
