"""Bars of the problem that tests hold controllers and policies to (issue #23): each from the
protocol or the target it states, never from a measured result."""

from __future__ import annotations

import math

from cdpr_ros.rl.task import TaskConfig

WAYPOINT_REACHED_RMS_M = math.sqrt(3) * TaskConfig().tolerance
"""Waypoint protocol: 17.3 mm, the most a run that reaches every waypoint can score (reached =
within the 1 cm tolerance on every axis, so an error of at most sqrt(3) x 1 cm)."""

TIMED_TRACKING_M = 0.005
"""Timed tracking at 10 Hz: issue #14's target for a tracking controller (README: "best RL
<= 5 mm on the circle at 10 Hz")."""
