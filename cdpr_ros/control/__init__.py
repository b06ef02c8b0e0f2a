"""Controllers: one interface (reset, compute(state, setpoint, dt) -> tensions)."""

from cdpr_ros.control.base import Controller, Setpoint, State
from cdpr_ros.control.pid import PIDController, PIDGains

__all__ = ["Controller", "PIDController", "PIDGains", "Setpoint", "State"]
