"""``model_based_controller``: the core's inverse-dynamics controller as a node.

Gains: the tuned table (config/model_based_gains.yaml) for the control period, or ``kp``,
``ki``, ``kd`` (:mod:`cdpr_ros.nodes.tuned_gains`). Diagnostics add the count of wrenches
projected because no tensions within the limits produce them.
"""

from __future__ import annotations

from typing import Any

from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import controller_name_param
from cdpr_ros.nodes.tuned_gains import TunedGainsNode, tuned_gains_params
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

_DEFAULTS = ModelBasedGains()
PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("model_based"),
    *tuned_gains_params("model_based"),
    Param("kp", _DEFAULTS.kp, "position gain (acceleration per metre of error)", unit="1/s^2",
          low=0.0, high=1e6),
    Param("ki", _DEFAULTS.ki, "integral gain", unit="1/s^3", low=0.0, high=1e8),
    Param("kd", _DEFAULTS.kd, "velocity gain", unit="1/s", low=0.0, high=1e4),
    Param("i_limit", _DEFAULTS.i_limit, "bound on the integral term's acceleration",
          unit="m/s^2", low=0.0, high=100.0),
    Param("max_accel", _DEFAULTS.max_accel,
          "bound on the feedback acceleration (a large error is closed at this, no harder)",
          unit="m/s^2", low=0.01, high=1000.0),
    Param("jerk_ff", _DEFAULTS.jerk_ff,
          "feed the reference jerk forward (from successive setpoints' accelerations)"),
    Param("max_tension_rate", 0.0, "bound on each cable's tension change per second (0 = none)",
          unit="N/s", low=0.0, high=1e6),
)
class ModelBasedControllerNode(TunedGainsNode):
    gains_type = ModelBasedGains
    gain_params = ("kp", "ki", "kd", "i_limit", "max_accel", "jerk_ff")

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("model_based_controller", PARAMETERS, **kwargs)
        self.model_based = ModelBasedController(self.robot, self.gains_of(self.values),
                                                self.values["max_tension_rate"])
        self.log_gains("model-based", self.model_based.gains, f", {self.robot.n_cables} cables")
        self.start()

    @property
    def controller(self) -> ModelBasedController:
        return self.model_based

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if self.gains_changed(changes):
            self.model_based.gains = self.gains_of(self.values)
        if "max_tension_rate" in changes:
            self.model_based.max_tension_rate = float(self.values["max_tension_rate"])

    def diagnostic_values(self) -> dict[str, Any]:
        return {"projected_wrenches": self.model_based.projections,
                "computed": self.model_based.steps}


def main(args: list[str] | None = None) -> int:
    return run_node(ModelBasedControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
