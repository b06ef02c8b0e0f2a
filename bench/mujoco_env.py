"""Env-steps per second of the batched env on the MuJoCo plant: rows of ``python -m bench``'s
env table, beside the fine plant's.

``CDPRVecEnv`` with ``mode: mujoco`` (dt = 0.1 s: 100 MuJoCo RK4 steps of 1 ms per env-step,
uniformly random actions, auto-reset) on the point-mass model of ``config/robot_cdpr4.yaml``
and on the box with the cables tied to its top corners, at N = 1, 64 and 512: the robots
stepped in ``mujoco.rollout`` on one thread per core (what the plant does) against the loop
over robots and MuJoCo steps in Python that it replaced (``stepper = "loop"``, bit for bit the
same states), stepped in turn in the same run. Each figure is N over the median time of one
env-step.

``python -m bench.mujoco_env`` measures these rows alone (``--seconds`` per row).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

from cdpr_ros import progress
from cdpr_ros.model.robot import RobotDescription, load_robot

MUJOCO_SIZES = (1, 64, 512)
MUJOCO_MODELS = ("point", "box")
CORNERS = [[-0.05, -0.05, 0.05], [0.05, -0.05, 0.05], [0.05, 0.05, 0.05],
           [-0.05, 0.05, 0.05]]


def bench_robot(model: str) -> RobotDescription:
    """The point-mass robot, or the same robot with a 10 cm box tied at its top corners."""
    robot = load_robot()
    if model == "point":
        return robot
    data = robot.to_dict()
    data["end_effector"] = {"size": [0.1, 0.1, 0.1], "attachments": CORNERS}
    return RobotDescription.from_dict(data)


def paired_rates(vecs: dict[str, Any], n: int, seconds: float,
                 min_steps: int = 3) -> dict[str, float]:
    """N over the median time of one ``step`` of each VecEnv in ``vecs`` (uniformly random
    actions), stepped in turn, one step each, for ``seconds`` and at least ``min_steps``
    rounds: on a shared machine both see the same load."""
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1.0, 1.0, (n, 4)).astype(np.float32) for _ in range(8)]
    for vec in vecs.values():
        vec.step(actions[0])  # the thread pool starts on first use
    times: dict[str, list[float]] = {name: [] for name in vecs}
    start = time.perf_counter()
    rounds = 0
    while rounds < min_steps or time.perf_counter() - start < seconds:
        for name, vec in vecs.items():
            t0 = time.perf_counter()
            vec.step(actions[rounds % 8])
            times[name].append(time.perf_counter() - t0)
        rounds += 1
    return {name: n / statistics.median(t) for name, t in times.items()}


def bench_mujoco_env(seconds: float) -> list[dict[str, Any]]:
    """One row per model and N: ``steps_per_s`` (rollout), ``loop_steps_per_s``, ``speedup``;
    ``seconds`` of stepping per row."""
    from cdpr_ros.rl.env import CDPRVecEnv
    from cdpr_ros.rl.task import TaskConfig

    rows = []
    for model in MUJOCO_MODELS:
        robot = bench_robot(model)
        for n in MUJOCO_SIZES:
            vecs = {}
            for stepper in ("rollout", "loop"):
                vecs[stepper] = CDPRVecEnv(n, robot, TaskConfig(mode="mujoco"), seed=0)
                vecs[stepper].reset()
                vecs[stepper].task.plant.stepper = stepper  # type: ignore[union-attr]
            rates = paired_rates(vecs, n, seconds)
            progress.advance(2, doing=f"mujoco {model} plant, N = {n}")
            rows.append({"plant": "mujoco", "model": model, "n": n,
                         "steps_per_s": rates["rollout"], "loop_steps_per_s": rates["loop"],
                         "speedup": rates["rollout"] / rates["loop"],
                         "threads": min(n, len(os.sched_getaffinity(0))) if n > 1 else 0})
    return rows


def rows_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The MuJoCo rows of the env table (columns of ``bench.__main__.env_markdown``)."""
    return [f"| mujoco ({r['model']}) | {r['n']} | {r['steps_per_s']:.0f} | "
            f"{r['loop_steps_per_s']:.0f} (Python loop) | x{r['speedup']:.1f} | – |" for r in rows]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.mujoco_env", description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="s of stepping per row (both steppers)")
    args = parser.parse_args(argv)
    rows = bench_mujoco_env(args.seconds)
    print("| plant | N | env-steps/s | before | speed-up | target |\n|---|---|---|---|---|---|")
    print("\n".join(rows_markdown(rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
