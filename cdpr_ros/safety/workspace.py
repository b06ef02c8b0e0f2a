"""Workspace guard: the end effector must stay in the workspace box grown by a margin.

The margin box models the frame and the floor: a position outside it is a fault. The guard
returns where the end effector stops (the point of the margin box nearest to where it would
have gone) and why, and latches until :meth:`clear`.
"""

from __future__ import annotations

import math

import numpy as np

from cdpr_ros.model.robot import Box

AXES = "xyz"


class WorkspaceGuard:
    """Check positions against ``workspace`` grown by ``margin`` (m) on every side."""

    def __init__(self, workspace: Box, margin: float) -> None:
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"workspace margin must be a finite number >= 0 m, got {margin}")
        self.workspace = workspace
        self.margin = margin
        self.low = workspace.low - margin
        self.high = workspace.high + margin
        self.tripped = False
        self.reason = ""
        self.trips = 0

    def check(self, position: np.ndarray) -> np.ndarray | None:
        """None if ``position`` is inside; else trip and return the stop point on the boundary."""
        p = np.asarray(position, dtype=np.float64)
        if bool(np.all((p >= self.low) & (p <= self.high))):
            return None
        stop = np.clip(p, self.low, self.high)
        if not self.tripped:
            out = [f"{AXES[i]}={p[i]:.3f}" for i in range(3)
                   if not self.low[i] <= p[i] <= self.high[i]]
            self.reason = (f"end effector left the workspace + {self.margin} m margin "
                           f"({', '.join(out)}; box {self.low.round(3).tolist()}.."
                           f"{self.high.round(3).tolist()})")
            self.tripped = True
            self.trips += 1
        return stop

    def clear(self) -> bool:
        """Clear the fault; True if it was tripped."""
        was = self.tripped
        self.tripped, self.reason = False, ""
        return was
