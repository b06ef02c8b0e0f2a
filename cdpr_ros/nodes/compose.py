"""``ros2 run cdpr_ros compose <node> [<node> ...] --ros-args ...``: several of the package's
nodes in one process on one executor, as ROS 2 components run in a container.

On two cores the graph's three processes take turns on the CPUs; composed, one executor in one
process wakes for all of them, with no switch between processes on the way round the loop
(``python -m bench.loop``, variant ``+composed``).

Each node takes the command line's ``--ros-args``: a params file's section by node name
(``sim_node:``, ``pid_controller:``, ``/**:`` for all), while ``-p name:=value`` reaches every
node that declares ``name``. Node names stay the executables' names; a remap of ``__node``
would rename them all, and is refused.

    compose sim_node pid_controller trajectory_publisher --ros-args --params-file graph.yaml
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

from rclpy.node import Node

from cdpr_ros.ros.runner import run_nodes

COMPOSABLE: dict[str, str] = {
    "sim_node": "sim_node.sim_node:SimNode",
    "pid_controller": "cdpr_ros.nodes.pid_controller:PIDControllerNode",
    "model_based_controller": "cdpr_ros.nodes.model_based_controller:ModelBasedControllerNode",
    "box_model_based_controller":
        "cdpr_ros.nodes.box_model_based_controller:BoxModelBasedControllerNode",
    "policy_controller": "cdpr_ros.nodes.policy_controller:PolicyControllerNode",
    "trajectory_publisher": "cdpr_ros.nodes.trajectory_publisher:TrajectoryPublisher",
    "command_arbiter": "cdpr_ros.nodes.command_arbiter:CommandArbiter",
    "state_estimator": "cdpr_ros.nodes.state_estimator:StateEstimatorNode",
    "bag_recorder": "cdpr_ros.nodes.bag_recorder:BagRecorder",
}
"""The nodes that compose: executable name -> node class (the servo driver, the player and the
Foxglove bridge own hardware, a clock or a server and keep a process of their own)."""


def node_names(argv: list[str]) -> list[str]:
    """The node names before ``--ros-args``, checked: known, each once, at least one."""
    end = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    names = argv[1:end]
    if not names:
        raise ValueError(f"name the nodes to compose, of: {', '.join(COMPOSABLE)}")
    unknown = [n for n in names if n not in COMPOSABLE]
    if unknown:
        raise ValueError(f"cannot compose {', '.join(map(repr, unknown))}: the composable nodes "
                         f"are {', '.join(COMPOSABLE)}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{', '.join(map(repr, twice))} named twice: one node of each name "
                         "per process")
    ros_args = argv[end:]
    if any(a.startswith("__node:=") or a.startswith("__name:=") for a in ros_args):
        raise ValueError("a __node remap would give every composed node the same name; "
                         "compose keeps each node's own name")
    return names


def factory(name: str) -> Callable[[], Node]:
    module, cls = COMPOSABLE[name].split(":")
    return getattr(importlib.import_module(module), cls)


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if any(a in ("-h", "--help") for a in argv[1:argv.index("--ros-args")
                                                if "--ros-args" in argv else None]):
        print(f"usage: compose <node> [<node> ...] [--ros-args ...]\n\n{__doc__}\n"
              f"composable nodes: {', '.join(COMPOSABLE)}")
        return 0
    try:
        names = node_names(argv)
    except ValueError as exc:
        print(f"compose: error: {exc}", file=sys.stderr)
        return 2
    return run_nodes([factory(n) for n in names], [argv[0], *argv[1 + len(names):]], names)


if __name__ == "__main__":
    raise SystemExit(main())
