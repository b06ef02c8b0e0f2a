"""``cdpr-train``: train one algorithm from ``config/train/<algo>.yaml``.

``cdpr-train export NAME [--all] [--dir DIR]`` writes the pickle-free export of a policy of the
manifest (what the nodes run); training exports the policy it saves.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdpr_ros.paths import config_dir, policies_dir


def export_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="cdpr-train export",
                                     description="write <name>.npz + <name>.policy.json and "
                                                 "list them in the manifest")
    parser.add_argument("names", nargs="*", help="policies of the manifest")
    parser.add_argument("--all", action="store_true", help="every policy of the manifest")
    parser.add_argument("--dir", type=Path, default=None,
                        help="folder of the manifest (default: policies/)")
    args = parser.parse_args(argv)
    if not args.names and not args.all:
        parser.error("give policy names or --all")

    from cdpr_ros.control.policy_export import export_all, export_policy
    from cdpr_ros.rl.manifest import PolicyError

    try:
        done = (export_all(args.dir) if args.all
                else {name: export_policy(name, args.dir) for name in args.names})
    except PolicyError as exc:
        print(f"cdpr-train export: {exc}", file=sys.stderr)
        return 1
    for name, export in done.items():
        print(f"exported {name}: {export['spec']} + {export['weights']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["export"]:
        return export_main(argv[1:])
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
    from cdpr_ros.control.policy_export import export_policy

    export = export_policy(spec.name, out)
    print(f"exported {out / export['spec']} + {export['weights']} (what the nodes run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
