"""``make demo``: the whole simulated graph as separate processes, one run, one report.

Starts sim_node (``--plant mujoco``, ``make demo PLANT=mujoco``: on MuJoCo), pid_controller,
policy_controller, trajectory_publisher, command_arbiter and foxglove_bridge (the live view;
its URL is printed) (installed executables, ``config/demo.yaml``), then drives segments
through ROS parameters: PID on the circle, a runtime swap to the RL policy on the circle, then
PID on a spiral.
A bag_recorder, started first and stopped last, records the run into ``<out>/bag`` (MCAP).
Prints a per-segment table and writes ``<out>/summary.json`` and ``<out>/tracking.png``.
Ctrl-C (or SIGTERM) stops every node; nothing is left running.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from cdpr_ros.orchestration.demo import SIM_PLANTS, run
from cdpr_ros.orchestration.robot_side import ROBOT_SIDES


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cdpr-demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="about this long, s")
    parser.add_argument("--policy", default="ppo_residual", help="policy for the swap segment")
    parser.add_argument("--rate", type=float, default=10.0, help="control rate, Hz")
    parser.add_argument("--out", default="runs/latest", help="output folder")
    parser.add_argument("--robot", choices=ROBOT_SIDES, default="sim",
                        help="robot side: sim (sim_node) or servo (servo_driver over the bus "
                        "in config/demo.yaml + state_estimator)")
    parser.add_argument("--plant", choices=SIM_PLANTS, default="point",
                        help="the sim's plant: point (the point mass) or mujoco (MuJoCo, the "
                        "model built from the robot description)")
    parser.add_argument("--mujoco-model", default="", metavar="MAPPING_YAML",
                        help="with --plant mujoco: a user's MJCF through its mapping YAML")
    parser.add_argument("--foxglove-port", type=int, default=8765,
                        help="foxglove_bridge's WebSocket port on 127.0.0.1 (0: any free "
                        "port, -1: no bridge)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return run(Path(args.out), args.policy, args.duration, args.rate, args.robot,
                   args.foxglove_port, args.plant, args.mujoco_model)
    except KeyboardInterrupt:
        print("\ninterrupted: all nodes stopped", file=sys.stderr)
        return 130
    except (RuntimeError, TimeoutError, FileNotFoundError, ValueError) as exc:
        print(f"demo failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
