"""``model_based_controller``: the core's inverse-dynamics controller as a node.

Gains: with ``use_tuned_gains`` (default) the tuned table (``gains_file``, default
config/model_based_gains.yaml) for the current control period, re-read when ``control_rate``
changes; otherwise ``kp``, ``ki``, ``kd``. Setting ``kp``/``ki``/``kd`` while
``use_tuned_gains`` is true is rejected unless the same request sets it false. Diagnostics add
the count of wrenches projected because no tensions within the limits produce them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.control.gains import load_table
from cdpr_ros.control.model_based import ModelBasedController, ModelBasedGains
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, controller_name_param
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

_DEFAULTS = ModelBasedGains()
PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("model_based"),
    Param("use_tuned_gains", True, "take Kp, Ki, Kd from gains_file for the current control "
          "period"),
    Param("gains_file", "",
          "tuned gains YAML ('' = the package's config/model_based_gains.yaml)",
          read_only=True),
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
GAIN_PARAMS = ("kp", "ki", "kd", "i_limit", "max_accel", "jerk_ff")
TUNED = ("kp", "ki", "kd")  # what the tuned table gives


def gains_of(values: dict[str, Any]) -> ModelBasedGains:
    """The gains for a node's parameter values (the tuned table read for 1 / control_rate)."""
    gains = {name: values[name] for name in GAIN_PARAMS}
    if values["use_tuned_gains"]:
        path = Path(values["gains_file"]) if values["gains_file"] else None
        tuned = load_table(ModelBasedGains, path, 1.0 / float(values["control_rate"]))
        gains.update({name: getattr(tuned, name) for name in TUNED})
    return ModelBasedGains(**gains)


def gains_error(values: dict[str, Any]) -> str | None:
    try:
        gains_of(values)
    except (TypeError, ValueError, FileNotFoundError) as exc:
        return f"gains_file: {exc}" if values["use_tuned_gains"] else str(exc)
    return None


class ModelBasedControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("model_based_controller", PARAMETERS, **kwargs)
        self.model_based = ModelBasedController(self.robot, gains_of(self.values),
                                                self.values["max_tension_rate"])
        g = self.model_based.gains
        self.get_logger().info(
            f"model-based kp={g.kp:.3f} ki={g.ki:.3f} kd={g.kd:.3f} "
            f"({'tuned' if self.values['use_tuned_gains'] else 'manual'}) "
            f"at {1 / self.dt:g} Hz, {self.robot.n_cables} cables")
        self.start()

    @property
    def controller(self) -> ModelBasedController:
        return self.model_based

    def start_error(self, values: dict[str, Any]) -> str | None:
        return gains_error(values)

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if set(TUNED) & set(changes) and values["use_tuned_gains"]:
            return "kp/ki/kd are taken from the tuned table: set use_tuned_gains to false too"
        return gains_error(values)

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if set(changes) & {*GAIN_PARAMS, "use_tuned_gains", "control_rate"}:
            self.model_based.gains = gains_of(self.values)
        if "max_tension_rate" in changes:
            self.model_based.max_tension_rate = float(self.values["max_tension_rate"])

    def diagnostic_values(self) -> dict[str, Any]:
        return {"projected_wrenches": self.model_based.projections,
                "computed": self.model_based.steps}


def main(args: list[str] | None = None) -> int:
    return run_node(ModelBasedControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
