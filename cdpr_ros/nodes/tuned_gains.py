"""What the controller nodes with a tuned-gains table share (``pid_controller``,
``model_based_controller``).

With ``use_tuned_gains`` (default) Kp, Ki, Kd come from the tuned table (``gains_file``, '' =
the package's ``config/<kind>_gains.yaml``) for the current control period, re-read when
``control_rate`` changes; otherwise from the ``kp``, ``ki``, ``kd`` parameters. Setting
``kp``/``ki``/``kd`` while ``use_tuned_gains`` is true is rejected unless the same request sets
it false.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.control.gains import load_table
from cdpr_ros.nodes.controller_node import ControllerNode
from cdpr_ros.ros.params import Param

TUNED = ("kp", "ki", "kd")
"""What the tuned table gives."""


def tuned_gains_params(kind: str) -> tuple[Param, Param]:
    """The ``use_tuned_gains`` and ``gains_file`` parameters of a ``kind`` controller."""
    return (Param("use_tuned_gains", True, "take Kp, Ki, Kd from gains_file for the current "
                  "control period"),
            Param("gains_file", "", f"tuned gains YAML ('' = the package's "
                  f"config/{kind}_gains.yaml)", read_only=True))


class TunedGainsNode(ControllerNode):
    """A controller node whose gains are a ``gains_type`` dataclass built from the parameters
    named in ``gain_params`` and, with ``use_tuned_gains``, the tuned table."""

    gains_type: type[Any]
    gain_params: tuple[str, ...]

    def gains_of(self, values: dict[str, Any]) -> Any:
        """The gains for parameter ``values`` (the tuned table read for 1 / control_rate)."""
        gains = {name: values[name] for name in self.gain_params}
        if values["use_tuned_gains"]:
            path = Path(values["gains_file"]) if values["gains_file"] else None
            tuned = load_table(self.gains_type, path, 1.0 / float(values["control_rate"]))
            gains.update({name: getattr(tuned, name) for name in TUNED})
        return self.gains_type(**gains)

    def gains_error(self, values: dict[str, Any]) -> str | None:
        try:
            self.gains_of(values)
        except (TypeError, ValueError, FileNotFoundError) as exc:
            return f"gains_file: {exc}" if values["use_tuned_gains"] else str(exc)
        return None

    def start_error(self, values: dict[str, Any]) -> str | None:
        return self.gains_error(values)

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if set(TUNED) & set(changes) and values["use_tuned_gains"]:
            return "kp/ki/kd are taken from the tuned table: set use_tuned_gains to false too"
        return self.gains_error(values)

    def gains_changed(self, changes: dict[str, Any]) -> bool:
        """Whether committed ``changes`` change the gains."""
        return bool(set(changes) & {*self.gain_params, "use_tuned_gains", "control_rate"})

    def log_gains(self, label: str, gains: Any, extra: str = "") -> None:
        self.get_logger().info(
            f"{label} kp={gains.kp:.3f} ki={gains.ki:.3f} kd={gains.kd:.3f} "
            f"({'tuned' if self.values['use_tuned_gains'] else 'manual'}) "
            f"at {1 / self.dt:g} Hz{extra}")
