"""``policy_controller``: an RL policy from ``policies/`` as a controller node.

``policy`` names a manifest entry (``trpo``, ``ppo``, ``ppo_discrete``, ``ddpg``, ``td3``) or a
zip path. Changing it at runtime is checked at once (known name, file present, sha256) and
rejected with the reason if that fails; the model is then loaded in a background thread and
swapped in atomically, so the control loop never waits for a load and never runs a half-built
policy. Inference uses :class:`~cdpr_ros.control.policy.FastPolicy`, not ``predict()``.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from cdpr_ros.control.policy import PolicyController, resolve_policy
from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, controller_name_param
from cdpr_ros.rl.manifest import PolicyError, sha256_mismatch
from cdpr_ros.ros.params import Param, ParameterTable
from cdpr_ros.ros.runner import run_node

PARAMETERS = CONTROLLER_PARAMETERS + ParameterTable(
    controller_name_param("policy", "'policy' = the policy's name"),
    Param("policy", "trpo",
          "policy name in the manifest (trpo, ppo, ppo_discrete, ddpg, td3) or a zip path"),
    Param("policies_dir", "", "folder holding manifest.json ('' = the package's policies/)",
          read_only=True),
)


class PolicyControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("policy_controller", PARAMETERS, **kwargs)
        folder = self.values["policies_dir"]
        self.policies_dir = Path(folder) if folder else None
        try:
            self._policy = PolicyController.from_name(self.robot, self.values["policy"],
                                                      self.policies_dir)
        except PolicyError as exc:
            raise ValueError(f"policy: {exc}") from exc
        if self.controller_name == "policy":
            self.controller_name = self._policy.name
        self._loading: threading.Thread | None = None
        self.get_logger().info(f"policy {self._policy.name!r} loaded "
                               f"({self._policy.model.__class__.__name__})")
        self.start()

    @property
    def controller(self) -> PolicyController:
        return self._policy

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if "policy" not in changes:
            return None
        try:
            zip_path, entry = resolve_policy(str(changes["policy"]), self.policies_dir)
            if (mismatch := sha256_mismatch(zip_path, entry)) is not None:
                return mismatch
        except PolicyError as exc:
            return str(exc)
        if self._loading is not None and self._loading.is_alive():
            return "a policy is still loading; try again in a moment"
        return None

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if "policy" in changes:
            name = str(self.values["policy"])
            self._loading = threading.Thread(target=self._load, args=(name,), daemon=True)
            self._loading.start()

    def _load(self, name: str) -> None:
        try:
            new = PolicyController.from_name(self.robot, name, self.policies_dir)
        except PolicyError as exc:
            self.get_logger().error(f"keeping policy {self._policy.name!r}: {exc}")
            return
        follow = self.controller_name == self._policy.name
        self._policy = new  # one reference assignment: the next period uses the new policy
        if follow:
            self.controller_name = new.name
        self.get_logger().info(f"switched to policy {new.name!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(PolicyControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
