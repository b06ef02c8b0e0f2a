"""``policy_controller``: an RL policy from ``policies/`` as a controller node.

The node runs only the pickle-free export (:mod:`cdpr_ros.policy.file_format`: ``.npz``
weights loaded with ``allow_pickle=False`` plus a JSON spec), never an SB3 zip, and only files
listed with a matching sha256 in the package's ``policies/manifest.json`` or in the one
``trusted_manifest`` named at start-up (read-only). ``policy`` names a manifest entry (``trpo``,
``ppo``, ``ppo_discrete``, ``ddpg``, ``td3``, ...) or the path of a listed export file.

A change of ``policy`` at run time is loaded and checked completely while the request is
validated (a load takes milliseconds): a file that is not listed, does not match its sha256 or
does not parse is refused with the reason and ``policy`` keeps naming the running policy. An
accepted one is swapped in with one reference assignment, so the control loop never runs a
half-built policy. Inference is :class:`~cdpr_ros.control.network.PolicyNetwork` (numpy).

Control rate: a policy is trained at one control period, its task config's ``dt`` (the spec's
``dt``), unless it was trained at several (``dt_obs``: the period is in its observation). At
start-up and on each change of ``control_rate`` or ``policy``, a period 1/``control_rate`` that
differs from ``dt`` (relative tolerance 1e-6) of a single-rate policy is logged as a WARNING
and is a WARN on ``/diagnostics``; with ``strict_rate`` it is refused: the node does not start
(exit 1, the error names ``control_rate`` and ``dt``) and a ``set_parameters`` that would make
it so is refused with that reason, the parameters unchanged.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from cdpr_ros.nodes.controller_node import PARAMETERS as CONTROLLER_PARAMETERS
from cdpr_ros.nodes.controller_node import ControllerNode, controller_name_param
from cdpr_ros.policy.controller import PolicyController
from cdpr_ros.policy.factory import policy_from_file
from cdpr_ros.policy.file_format import RUNTIMES, manifest_path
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
    Param("runtime", "numpy",
          "what runs the network: numpy on the export's weights, or onnxruntime on its ONNX "
          "file (both listed with their sha256; neither imports torch or SB3)",
          choices=RUNTIMES, read_only=True),
    Param("strict_rate", False,
          "refuse a control_rate whose period differs from the policy's trained dt (a policy "
          "trained at several rates takes any); false: warn"),
)
RATE_TOLERANCE = 1e-6
"""Relative tolerance between 1/control_rate and the policy's trained dt."""


def rate_mismatch(control_rate: float, policy: PolicyController) -> str | None:
    """Why running ``policy`` at ``control_rate`` is off its training, or None (same period, or
    a policy trained at several rates, ``dt_obs``)."""
    config = policy.config
    period = 1.0 / float(control_rate)
    if config.dt_obs or math.isclose(period, config.dt, rel_tol=RATE_TOLERANCE):
        return None
    return (f"control period {period:g} s (control_rate {float(control_rate):g} Hz) differs "
            f"from the trained dt {config.dt:g} s of policy {policy.name!r} "
            f"(control_rate {1.0 / config.dt:g} Hz)")


class PolicyControllerNode(ControllerNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("policy_controller", PARAMETERS, **kwargs)
        try:
            self.trusted: Path | None = manifest_path(self.values["trusted_manifest"])
        except PolicyError as exc:
            raise ValueError(f"trusted_manifest: {exc}") from exc
        try:
            self._policy = self._load(self.values["policy"])
        except PolicyError as exc:
            raise ValueError(f"policy: {exc}") from exc
        self.rate_warning: str | None = rate_mismatch(self.values["control_rate"], self._policy)
        if self.rate_warning and self.values["strict_rate"]:
            raise ValueError(f"strict_rate: {self.rate_warning}")
        if self.controller_name == "policy":
            self.controller_name = self._policy.name
        self._candidate: tuple[str, PolicyController] | None = None
        self.get_logger().info(f"policy {self._policy.name!r} loaded "
                               f"({self._policy.fast.head} head, {len(self._policy.fast.layers)} "
                               f"layers, trained dt {self._policy.config.dt:g} s"
                               f"{' and multi-rate' if self._policy.config.dt_obs else ''})")
        if self.rate_warning:
            self.get_logger().warning(self.rate_warning)
        self.start()

    def _load(self, name_or_path: str) -> PolicyController:
        return policy_from_file(self.robot, name_or_path, self.trusted, self.values["runtime"])

    @property
    def controller(self) -> PolicyController:
        return self._policy

    def diagnostic_warnings(self) -> list[str]:
        return [self.rate_warning] if self.rate_warning else []

    def diagnostic_values(self) -> dict[str, Any]:
        config = self._policy.config
        return {"policy": self._policy.name, "runtime": self.values["runtime"],
                "trained_dt_s": f"{config.dt:g}",
                "multi_rate": config.dt_obs, "strict_rate": self.values["strict_rate"]}

    def change_error(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        policy = self._policy
        if "policy" in changes:
            value = str(changes["policy"])
            try:
                policy = self._load(value)
            except PolicyError as exc:
                self.get_logger().error(f"refused policy {value!r}, keeping "
                                        f"{self._policy.name!r}: {exc}")
                return str(exc)
            self._candidate = (value, policy)
        if values["strict_rate"] and {"policy", "control_rate", "strict_rate"} & set(changes):
            reason = rate_mismatch(values["control_rate"], policy)
            if reason:
                self._candidate = None
                self.get_logger().error(f"refused {', '.join(sorted(changes))}: strict_rate: "
                                        f"{reason}")
                return f"strict_rate: {reason}"
        return None

    def apply_parameters(self, changes: dict[str, Any]) -> None:
        if "policy" in changes:
            self._switch_policy()
        if {"policy", "control_rate"} & set(changes):
            before, self.rate_warning = self.rate_warning, rate_mismatch(
                self.values["control_rate"], self._policy)
            if self.rate_warning:
                self.get_logger().warning(self.rate_warning)
            elif before:
                self.get_logger().info(f"control period {self.dt:g} s matches the policy "
                                       f"{self._policy.name!r}")

    def _switch_policy(self) -> None:
        value = str(self.values["policy"])
        if self._candidate is None or self._candidate[0] != value:  # not the one validated
            self._candidate = (value, self._load(value))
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
