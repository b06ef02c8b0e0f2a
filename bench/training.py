"""``python -m bench.training``: env-steps per second of PPO and TRPO training against the env
alone, and where the rest of the time goes (#16, item 6).

Each algorithm as ``config/train/<algo>.yaml`` builds it (its ``n_envs``, hyperparameters and
network), trained for ``--rollouts`` rollouts on one torch thread. The time is split by timing
the calls SB3 makes: ``step_wait`` of the VecEnv (the env), ``train`` (the gradient updates:
PPO's epochs of minibatches, TRPO's conjugate gradient and line search, the value function),
and the rest of ``collect_rollouts`` (the policy's forward pass on each batch of observations,
the rollout buffer, the callbacks). The env alone: the same VecEnv stepped with uniformly
random actions for as many steps, in the same run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.graph_env import ROOT
from cdpr_ros.progress import Progress, Stage
from cdpr_ros.provenance import command_line, write_results


def timed(obj: Any, name: str, totals: dict[str, float], key: str) -> None:
    """Wrap ``obj.name`` so that its wall time adds up in ``totals[key]``."""
    inner = getattr(obj, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - start

    setattr(obj, name, wrapper)


def bench_algo(algo: str, rollouts: int) -> dict[str, Any]:
    from gymnasium.spaces import Box

    from cdpr_ros.model.robot import load_robot
    from cdpr_ros.rl.training import TrainSpec, make_env, make_model, task_config

    spec = TrainSpec.from_yaml(ROOT / "config" / "train" / f"{algo}.yaml")
    robot = load_robot(spec.robot)
    monitor = Path(tempfile.mkdtemp(prefix="cdpr-bench-train-")) / "monitor"
    env = make_env(spec, robot, task_config(spec), spec.seed, monitor)
    model = make_model(spec, env, spec.lr0)
    n_steps = int(spec.hyperparams.get("n_steps", 2048))
    steps = rollouts * n_steps * spec.n_envs
    totals = {"env": 0.0, "train": 0.0, "collect": 0.0}
    timed(env, "step_wait", totals, "env")
    timed(model, "train", totals, "train")
    timed(model, "collect_rollouts", totals, "collect")
    model.learn(n_steps * spec.n_envs)  # warm-up: first calls, torch's lazy set-up
    totals.update(env=0.0, train=0.0, collect=0.0)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    env.close()

    alone = make_env(spec, robot, task_config(spec), spec.seed, monitor.with_name("alone"))
    alone.reset()
    rng = np.random.default_rng(0)
    space = alone.action_space
    assert isinstance(space, Box), f"{algo}: expected a Box action space, got {space}"
    actions = [rng.uniform(space.low, space.high, (spec.n_envs, *space.shape)).astype(
        np.float32) for _ in range(8)]
    start = time.perf_counter()
    for i in range(steps // spec.n_envs):
        alone.step(actions[i % len(actions)])
    env_alone = time.perf_counter() - start
    rest = wall - totals["collect"] - totals["train"]
    policy = totals["collect"] - totals["env"]
    return {"algo": algo, "n_envs": spec.n_envs, "n_steps": n_steps, "env_steps": steps,
            "training_steps_per_s": steps / wall, "env_alone_steps_per_s": steps / env_alone,
            "env_alone_over_training": (steps / env_alone) / (steps / wall),
            "share": {"env": totals["env"] / wall, "policy_and_buffer": policy / wall,
                      "gradient_updates": totals["train"] / wall, "other": rest / wall},
            "wall_s": wall}


def markdown(rows: list[dict[str, Any]], info: dict[str, Any]) -> str:
    lines = [f"Training throughput, {info['cpu']}, {info['cores']} cores, one torch thread; "
             "each algorithm as config/train/<algo>.yaml builds it. Shares of the training's "
             "wall time: the env's `step_wait`, the policy's forward pass and the rollout buffer "
             "(the rest of `collect_rollouts`), the gradient updates (`train`).", "",
             "| algorithm | n_envs | env-steps/s training | env-steps/s env alone | "
             "env alone / training | env | policy + buffer | gradient updates | other |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["share"]
        lines.append(f"| {r['algo']} | {r['n_envs']} | {r['training_steps_per_s']:.0f} | "
                     f"{r['env_alone_steps_per_s']:.0f} | x{r['env_alone_over_training']:.1f} | "
                     f"{100 * s['env']:.0f} % | {100 * s['policy_and_buffer']:.0f} % | "
                     f"{100 * s['gradient_updates']:.0f} % | {100 * s['other']:.0f} % |")
    return "\n".join(lines) + "\n"


def markdown_file(data: dict[str, Any]) -> str:
    """``results/training_speed.md`` from its JSON."""
    return (f"# `{data['provenance']['command']}`\n\n"
            + markdown(data["algos"], data["machine"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.training", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["ppo", "trpo"])
    parser.add_argument("--rollouts", type=int, default=4, help="timed rollouts per algorithm")
    parser.add_argument("--out", default=str(ROOT / "results" / "training_speed"),
                        help="write <out>.json and <out>.md ('' for neither)")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from bench.__main__ import machine

    info = machine()
    rows = []
    with Progress("python -m bench.training",
                  [Stage(a, 1, "runs") for a in args.algos]) as bar:
        for algo in args.algos:
            with bar.stage(algo):
                bar.update(doing=f"{args.rollouts} rollouts, then the env alone")
                rows.append(bench_algo(algo, args.rollouts))
                bar.advance()
    text = markdown(rows, info)
    print(text)
    if args.out:
        write_results(Path(f"{args.out}.json"), {"machine": info, "algos": rows}, markdown_file,
                      command_line("python -m bench.training",
                                   sys.argv[1:] if argv is None else argv))
        print(f"wrote {args.out}.json and {args.out}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
