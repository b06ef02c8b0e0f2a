"""Controllers: one interface (reset, compute(state, setpoint, dt) -> tensions)."""

from cdpr_ros.controllers.base import Controller, Setpoint, State
from cdpr_ros.controllers.pid import PIDController, PIDGains

__all__ = ["Controller", "PIDController", "PIDGains", "Setpoint", "State"]
