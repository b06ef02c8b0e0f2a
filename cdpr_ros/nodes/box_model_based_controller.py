"""``box_model_based_controller``: the box controller of the core (gain-scheduled LQI of a
rigid end effector on four cables, :mod:`cdpr_ros.control.box_model_based`) as a node.

It needs the end effector's orientation and angular velocity, which ``cdpr/state`` does not
carry: its state is ``cdpr/odometry`` (``nav_msgs/Odometry``, sim_node publishes one beside
each state with the same stamp; the MuJoCo plant's box orientation), the twist turned back to
the parent frame. Everything else is the controller base's: ``cdpr/setpoint`` in, stamped
``cdpr/cable_forces`` out, timer or lockstep trigger. A robot side that publishes no odometry
(the servo driver and the state estimator measure no orientation) leaves it waiting, and its
diagnostics say "no state yet".

The LQR weights and the integral's bounds are parameters, changeable at runtime (the gain is
computed afresh each period).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from nav_msgs.msg import Odometry
from rclpy.subscription import Subscription

from cdpr_ros.control.base import State
from cdpr_ros.control.box_model_based import CABLE_PATHS, BoxGains, BoxModelBasedController
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, Measured, controller_name_param
from cdpr_ros.ros.contract import ODOMETRY_QOS, ODOMETRY_TOPIC
from cdpr_ros.ros.conversions import stamp_to_ns
from cdpr_ros.ros.odometry import pose_of, world_twist
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

_DEFAULTS = BoxGains()
GAIN_PARAMS = tuple(f.name for f in fields(BoxGains))
PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("box_model_based"),
    Param("cable_paths", "auto", "the model's cable paths: straight lines, or the MuJoCo "
          "model's over the pulleys (auto: mujoco where the robot has pulleys)",
          choices=("auto", *CABLE_PATHS), read_only=True),
    Param("q_pos", _DEFAULTS.q_pos, "LQR weight on the position error", unit="1/m^2",
          low=0.0, high=1e12),
    Param("q_rot", _DEFAULTS.q_rot, "LQR weight on the rotation from the rest", unit="1/rad^2",
          low=0.0, high=1e12),
    Param("q_vel", _DEFAULTS.q_vel, "LQR weight on the velocity error", unit="s^2/m^2",
          low=0.0, high=1e12),
    Param("q_rate", _DEFAULTS.q_rate, "LQR weight on the angular rate", unit="s^2/rad^2",
          low=0.0, high=1e12),
    Param("r", _DEFAULTS.r, "LQR weight on the tensions", unit="1/N^2", low=1e-12, high=1e12),
    Param("q_int", _DEFAULTS.q_int, "LQR weight on the position error's integral (0: none)",
          unit="1/(m s)^2", low=0.0, high=1e12),
    Param("i_limit", _DEFAULTS.i_limit, "bound on the integral's norm", unit="m s",
          low=0.0, high=10.0),
    Param("max_error", _DEFAULTS.max_error, "bound on the position error the gain sees (a "
          "waypoint far away is approached as if this far)", unit="m", low=1e-4, high=10.0),
)


def measured_body(msg: Any) -> State:
    """The core's state of an Odometry message: position, parent-frame velocity,
    orientation (w x y z) and parent-frame angular velocity."""
    position, orientation = pose_of(msg)
    linear, angular = world_twist(msg)
    return State(position, linear, orientation, angular)


class BoxModelBasedControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("box_model_based_controller", PARAMETERS, **kwargs)
        paths = self.values["cable_paths"]
        try:
            self.box = BoxModelBasedController(self.robot, self.gains_of(self.values),
                                               None if paths == "auto" else paths)
        except ValueError as exc:  # a robot this controller is not for (cable count)
            raise ValueError(f"robot: {exc}") from exc
        g = self.box.gains
        self.get_logger().info(
            f"box LQI on {self.robot.n_cables} cables ({self.box.cable_paths} cable paths): "
            f"q_pos {g.q_pos:g}, q_int {g.q_int:g}, max_error {g.max_error:g} m; "
            f"state from {self.state_sub.topic_name}")
        self.start()

    @property
    def controller(self) -> BoxModelBasedController:
        return self.box

    @staticmethod
    def gains_of(values: dict[str, Any]) -> BoxGains:
        return BoxGains(**{name: float(values[name]) for name in GAIN_PARAMS})

    def subscribe_state(self) -> Subscription:
        return self.create_subscription(Odometry, ODOMETRY_TOPIC, self._on_state,
                                        ODOMETRY_QOS)

    def measure(self, msg: Any) -> Measured:
        return stamp_to_ns(msg.header.stamp), msg.header.frame_id, measured_body(msg)

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        try:
            self.gains_of(values)
        except ValueError as exc:
            return str(exc)
        return None

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if set(GAIN_PARAMS) & set(changes):
            self.box.gains = self.gains_of(self.values)

    def diagnostic_values(self) -> dict[str, Any]:
        return {"cable_paths": self.box.cable_paths,
                "integral_norm_m_s": f"{float((self.box.integral ** 2).sum()) ** 0.5:.6f}"}


def main(args: list[str] | None = None) -> int:
    return run_node(BoxModelBasedControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
