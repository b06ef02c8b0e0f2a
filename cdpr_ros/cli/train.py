"""``cdpr-train``: train one algorithm from ``config/train/<algo>.yaml``.

``cdpr-train export NAME [--all] [--dir DIR]`` writes the pickle-free export of a policy of the
manifest (what the nodes run); training exports the policy it saves.

``cdpr-train tune --config YAML --study NAME [--storage URL] [--trials N]`` runs one worker of an
Optuna study over the YAML's hyper-parameters (:mod:`cdpr_ros.evaluation.hpo`); more workers,
here or on other machines, join it with the same study name and storage.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cdpr_ros.cli import interruptible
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

    from cdpr_ros.policy.export import export_all, export_policy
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


def tune_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="cdpr-train tune",
        description="one worker of an Optuna study (TPE, median pruning) over a training "
                    "config's hyper-parameters; workers with the same --study and --storage "
                    "share it. At the end: the best trial and its config as best.yaml")
    parser.add_argument("--config", type=Path, required=True,
                        help="training YAML whose values are searched around")
    parser.add_argument("--study", required=True, help="study name (shared by its workers)")
    parser.add_argument("--storage", default=None,
                        help="SQLAlchemy URL (postgresql://..., mysql+pymysql://..., "
                             "sqlite:///FILE) or journal:PATH (a journal file on a shared disk); "
                             "default sqlite:///runs/optuna/STUDY.db")
    parser.add_argument("--trials", type=int, default=10, help="trials of this worker")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="steps per trial (default: the config's total_timesteps)")
    parser.add_argument("--seed", type=int, default=None,
                        help="this worker's sampler seed (default: random; give each worker "
                             "its own). Trials train with the config's seed")
    parser.add_argument("--evaluations", type=int, default=4,
                        help="scores per trial, the last at its end (the earlier ones feed "
                             "the pruner)")
    parser.add_argument("--log-dir", type=Path, default=None,
                        help="trial monitor CSVs and best.yaml (default: runs/optuna/STUDY)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)

    from cdpr_ros.evaluation.hpo import (
        OBJECTIVE,
        NoCompletedTrialError,
        TuneError,
        display_url,
        trial_stage,
        tune,
        worker_id,
    )
    from cdpr_ros.progress import Progress, Stage

    def announce(study: Any, url: str, seed: int) -> None:
        print(f"study {study.study_name} in {display_url(url)}: {len(study.trials)} trials so "
              f"far; worker {worker_id()} runs {args.trials} with sampler seed {seed} "
              f"(objective {OBJECTIVE}, minimized)", flush=True)

    # a stage per trial of this worker, in training steps (the config's unless --timesteps)
    steps = args.timesteps
    if steps is None and args.config.is_file():
        from cdpr_ros.rl.training import TrainSpec

        try:
            steps = TrainSpec.from_yaml(args.config).total_timesteps
        except (TypeError, ValueError):
            steps = None  # tune() says what is wrong with it
    stages = [Stage(trial_stage(k), max(steps or 1, 1), "steps")
              for k in range(1, max(args.trials, 0) + 1)]
    try:
        with Progress("cdpr-train tune", stages):
            result = tune(args.config, args.study, args.storage, args.trials, args.timesteps,
                          args.seed, args.evaluations, args.log_dir, args.threads, announce)
    except TuneError as exc:
        print(f"cdpr-train tune: {exc}", file=sys.stderr)
        return 2
    except NoCompletedTrialError as exc:
        print(f"cdpr-train tune: {exc}", file=sys.stderr)
        return 1
    best = result.best
    counts = ", ".join(f"{n} {state.lower()}" for state, n in sorted(result.states.items()))
    print(f"study {args.study}: {len(result.study.trials)} trials ({counts})")
    print(f"best trial {best.number} by {best.user_attrs.get('worker')}: "
          f"{OBJECTIVE} = {best.value:.6g}")
    for key, value in best.params.items():
        print(f"  {key}: {value}")
    print(f"wrote {result.best_yaml} (train it: cdpr-train --config {result.best_yaml})")
    return 0


@interruptible("cdpr-train")
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["export"]:
        return export_main(argv[1:])
    if argv[:1] == ["tune"]:
        return tune_main(argv[1:])
    parser = argparse.ArgumentParser(prog="cdpr-train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo",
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
    if args.algo is None and args.config is None:
        parser.error("give --algo or --config")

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
    from cdpr_ros.policy.export import export_policy

    export = export_policy(spec.name, out)
    print(f"exported {out / export['spec']} + {export['weights']} (what the nodes run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
