"""``policy_controller``: an RL policy from ``policies/`` as a controller node.

The node runs only the pickle-free export (:mod:`cdpr_ros.control.policy_file`: ``.npz``
weights loaded with ``allow_pickle=False`` plus a JSON spec), never an SB3 zip, and only files
listed with a matching sha256 in the package's ``policies/manifest.json`` or in the one
``trusted_manifest`` named at start-up (read-only). ``policy`` names a manifest entry (``trpo``,
``ppo``, ``ppo_discrete``, ``ddpg``, ``td3``, ...) or the path of a listed export file.

A change of ``policy`` at run time is loaded and checked completely while the request is
validated (a load takes milliseconds): a file that is not listed, does not match its sha256 or
does not parse is refused with the reason and ``policy`` keeps naming the running policy. An
accepted one is swapped in with one reference assignment, so the control loop never runs a
half-built policy. Inference is :class:`~cdpr_ros.control.network.PolicyNetwork` (numpy).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cdpr_ros.control.policy import PolicyController
from cdpr_ros.control.policy_file import manifest_path
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, controller_name_param
from cdpr_ros.rl.manifest import PolicyError
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("policy", "'policy' = the policy's name"),
    Param("policy", "trpo",
          "policy name in the manifest (trpo, ppo, ppo_discrete, ddpg, td3, ...) or the path "
          "of an exported .policy.json listed there; SB3 zips are refused"),
    Param("trusted_manifest", "",
          "a manifest.json (or its folder) whose listed exports may be loaded besides the "
          "package's policies/manifest.json ('' = the package's only)", read_only=True),
)


class PolicyControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("policy_controller", PARAMETERS, **kwargs)
        try:
            self.trusted: Path | None = manifest_path(self.values["trusted_manifest"])
        except PolicyError as exc:
            raise ValueError(f"trusted_manifest: {exc}") from exc
        try:
            self._policy = PolicyController.from_file(self.robot, self.values["policy"],
                                                      self.trusted)
        except PolicyError as exc:
            raise ValueError(f"policy: {exc}") from exc
        if self.controller_name == "policy":
            self.controller_name = self._policy.name
        self._candidate: tuple[str, PolicyController] | None = None
        self.get_logger().info(f"policy {self._policy.name!r} loaded "
                               f"({self._policy.fast.head} head, {len(self._policy.fast.layers)} "
                               f"layers)")
        self.start()

    @property
    def controller(self) -> PolicyController:
        return self._policy

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if "policy" not in changes:
            return None
        value = str(changes["policy"])
        try:
            candidate = PolicyController.from_file(self.robot, value, self.trusted)
        except PolicyError as exc:
            self.get_logger().error(f"refused policy {value!r}, keeping "
                                    f"{self._policy.name!r}: {exc}")
            return str(exc)
        self._candidate = (value, candidate)
        return None

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if "policy" not in changes:
            return
        value = str(self.values["policy"])
        if self._candidate is None or self._candidate[0] != value:  # not the one validated
            self._candidate = (value, PolicyController.from_file(self.robot, value,
                                                                 self.trusted))
        new = self._candidate[1]
        self._candidate = None
        follow = self.controller_name == self._policy.name
        self._policy = new  # one reference assignment: the next period uses the new policy
        if follow:
            self.controller_name = new.name
        self.get_logger().info(f"switched to policy {new.name!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(PolicyControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
