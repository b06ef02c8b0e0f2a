"""``pid_controller``: the cable-space PID of the core as a node.

Gains: with ``use_tuned_gains`` (default) the tuned table (``gains_file``, default
config/pid_gains.yaml) for the current control period, re-read when ``control_rate`` changes;
otherwise ``kp``, ``ki``, ``kd``. Setting ``kp``/``ki``/``kd`` while ``use_tuned_gains`` is
true is rejected unless the same request sets it false.
"""

from __future__ import annotations

from pathlib import Path

from cdpr_ros.control.pid import PIDController, PIDGains, load_gains
from cdpr_ros.nodes.controller_node import ControllerNode
from cdpr_ros.ros.params import describe
from cdpr_ros.ros.runner import run_node

GAIN_PARAMS = ("kp", "ki", "kd", "i_limit", "gravity_ff", "mapping")


class PIDControllerNode(ControllerNode):
    def __init__(self) -> None:
        super().__init__("pid_controller", "pid")
        defaults = PIDGains()
        self.declare_parameter("use_tuned_gains", True, describe(
            "take Kp, Ki, Kd from gains_file for the current control period"))
        self.declare_parameter("gains_file", "", describe(
            "tuned gains YAML ('' = the package's config/pid_gains.yaml)", read_only=True))
        self.declare_parameter("kp", defaults.kp, describe("proportional gain, N/m",
                                                           low=0.0, high=1e4))
        self.declare_parameter("ki", defaults.ki, describe("integral gain, N/(m s)",
                                                           low=0.0, high=1e4))
        self.declare_parameter("kd", defaults.kd, describe("derivative gain, N s/m",
                                                           low=0.0, high=1e4))
        self.declare_parameter("i_limit", defaults.i_limit, describe(
            "bound on the integral term, N", low=0.0, high=100.0))
        self.declare_parameter("gravity_ff", True, describe(
            "gravity feed-forward (transpose mapping; distribution always compensates)"))
        self.declare_parameter("mapping", "distribution", describe(
            "force-to-tension mapping", constraints="distribution | transpose"))
        gains_file = self.get_parameter("gains_file").value
        self.gains_file = Path(gains_file) if gains_file else None
        self.pid = PIDController(self.robot, self.gains({}))
        g = self.pid.gains
        self.get_logger().info(
            f"PID kp={g.kp:.3f} ki={g.ki:.3f} kd={g.kd:.3f} "
            f"({'tuned' if self.get_parameter('use_tuned_gains').value else 'manual'}) "
            f"at {1 / self.dt:g} Hz")
        self.start()

    def gains(self, changes: dict[str, object]) -> PIDGains:
        """The gains once ``changes`` are applied."""
        values = {name: self.value(name, changes) for name in GAIN_PARAMS}
        if self.value("use_tuned_gains", changes):
            rate = float(self.value("control_rate", changes))
            tuned = load_gains(self.gains_file, 1.0 / rate)
            values.update(kp=tuned.kp, ki=tuned.ki, kd=tuned.kd)
        return PIDGains(**values)

    @property
    def controller(self) -> PIDController:
        return self.pid

    def validate_parameters(self, changes: dict[str, object]) -> str | None:
        if {"kp", "ki", "kd"} & set(changes) and self.value("use_tuned_gains", changes):
            return "kp/ki/kd are taken from the tuned table: set use_tuned_gains to false too"
        try:
            self.gains(changes)
        except (TypeError, ValueError, FileNotFoundError) as exc:
            return str(exc)
        return None

    def apply_parameters(self, changes: dict[str, object]) -> None:
        if set(changes) & {*GAIN_PARAMS, "use_tuned_gains", "control_rate"}:
            self.pid.gains = self.gains(changes)


def main(args: list[str] | None = None) -> int:
    return run_node(PIDControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
