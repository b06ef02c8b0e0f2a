"""``pid_controller``: the cable-space PID of the core as a node.

Gains: the tuned table (config/pid_gains.yaml) for the control period, or ``kp``, ``ki``,
``kd`` (:mod:`cdpr_ros.nodes.tuned_gains`).
"""

from __future__ import annotations

from typing import Any

from cdpr_ros.control.pid import MAPPINGS, PIDController, PIDGains
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import controller_name_param
from cdpr_ros.nodes.tuned_gains import TunedGainsNode, tuned_gains_params
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

_DEFAULTS = PIDGains()
PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("pid"),
    *tuned_gains_params("pid"),
    Param("kp", _DEFAULTS.kp, "proportional gain", unit="N/m", low=0.0, high=1e4),
    Param("ki", _DEFAULTS.ki, "integral gain", unit="N/(m s)", low=0.0, high=1e4),
    Param("kd", _DEFAULTS.kd, "derivative gain", unit="N s/m", low=0.0, high=1e4),
    Param("i_limit", _DEFAULTS.i_limit, "bound on the integral term", unit="N",
          low=0.0, high=100.0),
    Param("gravity_ff", _DEFAULTS.gravity_ff,
          "gravity feed-forward (transpose mapping; distribution always compensates)"),
    Param("mapping", _DEFAULTS.mapping, "force-to-tension mapping", choices=MAPPINGS),
)


class PIDControllerNode(TunedGainsNode):
    gains_type = PIDGains
    gain_params = ("kp", "ki", "kd", "i_limit", "gravity_ff", "mapping")

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pid_controller", PARAMETERS, **kwargs)
        self.pid = PIDController(self.robot, self.gains_of(self.values))
        self.log_gains("PID", self.pid.gains)
        self.start()

    @property
    def controller(self) -> PIDController:
        return self.pid

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if self.gains_changed(changes):
            self.pid.gains = self.gains_of(self.values)


def main(args: list[str] | None = None) -> int:
    return run_node(PIDControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
