"""``pid_controller``: the cable-space PID of the core as a node.

Gains: with ``use_tuned_gains`` (default) the tuned table (``gains_file``, default
config/pid_gains.yaml) for the current control period, re-read when ``control_rate`` changes;
otherwise ``kp``, ``ki``, ``kd``. Setting ``kp``/``ki``/``kd`` while ``use_tuned_gains`` is
true is rejected unless the same request sets it false.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.control.gains import load_gains
from cdpr_ros.control.pid import MAPPINGS, PIDController, PIDGains
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, controller_name_param
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

_DEFAULTS = PIDGains()
PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("pid"),
    Param("use_tuned_gains", True, "take Kp, Ki, Kd from gains_file for the current control "
          "period"),
    Param("gains_file", "", "tuned gains YAML ('' = the package's config/pid_gains.yaml)",
          read_only=True),
    Param("kp", _DEFAULTS.kp, "proportional gain", unit="N/m", low=0.0, high=1e4),
    Param("ki", _DEFAULTS.ki, "integral gain", unit="N/(m s)", low=0.0, high=1e4),
    Param("kd", _DEFAULTS.kd, "derivative gain", unit="N s/m", low=0.0, high=1e4),
    Param("i_limit", _DEFAULTS.i_limit, "bound on the integral term", unit="N",
          low=0.0, high=100.0),
    Param("gravity_ff", _DEFAULTS.gravity_ff,
          "gravity feed-forward (transpose mapping; distribution always compensates)"),
    Param("mapping", _DEFAULTS.mapping, "force-to-tension mapping", choices=MAPPINGS),
)
GAIN_PARAMS = ("kp", "ki", "kd", "i_limit", "gravity_ff", "mapping")
TUNED = ("kp", "ki", "kd")  # what the tuned table gives


def gains_of(values: dict[str, Any]) -> PIDGains:
    """The gains for a node's parameter values (the tuned table read for 1 / control_rate)."""
    gains = {name: values[name] for name in GAIN_PARAMS}
    if values["use_tuned_gains"]:
        path = Path(values["gains_file"]) if values["gains_file"] else None
        tuned = load_gains(path, 1.0 / float(values["control_rate"]))
        gains.update({name: getattr(tuned, name) for name in TUNED})
    return PIDGains(**gains)


def gains_error(values: dict[str, Any]) -> str | None:
    try:
        gains_of(values)
    except (TypeError, ValueError, FileNotFoundError) as exc:
        return f"gains_file: {exc}" if values["use_tuned_gains"] else str(exc)
    return None


class PIDControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pid_controller", PARAMETERS, **kwargs)
        self.pid = PIDController(self.robot, gains_of(self.values))
        g = self.pid.gains
        self.get_logger().info(
            f"PID kp={g.kp:.3f} ki={g.ki:.3f} kd={g.kd:.3f} "
            f"({'tuned' if self.values['use_tuned_gains'] else 'manual'}) "
            f"at {1 / self.dt:g} Hz")
        self.start()

    @property
    def controller(self) -> PIDController:
        return self.pid

    def start_error(self, values: dict[str, Any]) -> str | None:
        return gains_error(values)

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if set(TUNED) & set(changes) and values["use_tuned_gains"]:
            return "kp/ki/kd are taken from the tuned table: set use_tuned_gains to false too"
        return gains_error(values)

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if set(changes) & {*GAIN_PARAMS, "use_tuned_gains", "control_rate"}:
            self.pid.gains = gains_of(self.values)


def main(args: list[str] | None = None) -> int:
    return run_node(PIDControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
