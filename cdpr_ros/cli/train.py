"""``cdpr-train``: train one algorithm from ``config/train/<algo>.yaml``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdpr_ros.paths import config_dir, policies_dir


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cdpr-train", description=__doc__)
    parser.add_argument("--algo", required=True,
                        help="trpo, ppo, ppo_discrete, td3 or ddpg (reads config/train/ALGO.yaml)")
    parser.add_argument("--config", type=Path, help="hyper-parameter YAML (overrides --algo's)")
    parser.add_argument("--out", type=Path, default=None,
                        help="policies folder (default: policies/)")
    parser.add_argument("--log-dir", type=Path, default=None,
                        help="monitor CSVs and curves (default: runs/train/<name>)")
    parser.add_argument("--steps", type=int, default=None,
                        help="override total steps (skips the fine-tuning stage)")
    parser.add_argument("--wall-time", type=float, default=None, help="wall-time limit, s")
    parser.add_argument("--name", default=None, help="policy name (default from the YAML)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--n-envs", type=int, default=None)
    parser.add_argument("--no-finetune", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)

    from cdpr_ros.rl.training import TrainSpec, train

    path = args.config or config_dir() / "train" / f"{args.algo}.yaml"
    if not path.is_file():
        print(f"cdpr-train: no hyper-parameter file {path}", file=sys.stderr)
        return 2
    try:
        spec = TrainSpec.from_yaml(path)
    except (TypeError, ValueError) as exc:
        print(f"cdpr-train: {path}: {exc}", file=sys.stderr)
        return 2
    if args.name:
        spec.name = args.name
    if args.seed is not None:
        spec.seed = args.seed
    if args.n_envs is not None:
        spec.n_envs = args.n_envs
    out = args.out or policies_dir()
    log_dir = args.log_dir or Path("runs") / "train" / spec.name
    entry = train(spec, out, log_dir, total_timesteps=args.steps,
                  wall_time_limit_s=args.wall_time, finetune=not args.no_finetune,
                  progress=not args.no_progress, threads=args.threads)
    print(f"saved {out / entry['file']}: {entry['steps']} steps in {entry['wall_time_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
