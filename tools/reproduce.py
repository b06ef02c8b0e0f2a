"""Retrain a shipped policy from its YAML and seed, and compare it with the shipped one.

    .venv/bin/python tools/reproduce.py trpo [--tolerance 0.0005]

Trains ``config/train/<name>.yaml`` into ``runs/reproduce/<name>`` (training is driven by
steps, so the wall-time limit must not be reached), measures the manifest's metrics, and
compares them with ``policies/manifest.json``: every metric within ``--tolerance`` metres.
It also says whether the network weights are identical. Writes the report to
``results/reproduction/<name>.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from cdpr_ros.evaluation.policy_metrics import measure_metrics
from cdpr_ros.paths import config_dir
from cdpr_ros.policy.controller import load_policy
from cdpr_ros.provenance import command_line, write_results
from cdpr_ros.rl.manifest import read_manifest
from cdpr_ros.rl.training import TrainSpec, train


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("name")
    parser.add_argument("--tolerance", type=float, default=0.0005, help="metres")
    parser.add_argument("--out", type=Path, default=Path("runs/reproduce"))
    parser.add_argument("--report-dir", type=Path, default=Path("results/reproduction"))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)

    shipped = read_manifest()["policies"].get(args.name)
    if shipped is None:
        print(f"no shipped policy {args.name!r}", file=sys.stderr)
        return 2
    spec = TrainSpec.from_yaml(config_dir() / "train" / f"{args.name}.yaml")
    out = args.out / args.name
    entry = train(spec, out / "policies", out / "log", progress=False)
    planned = [spec.total_timesteps] + ([spec.finetune["total_timesteps"]]
                                        if spec.finetune else [])
    done = [stage["steps"] for stage in entry["stages"]]
    shipped_steps = [stage["steps"] for stage in shipped["stages"]]
    new = measure_metrics(str(out / "policies" / entry["file"]))
    old = shipped["metrics"]
    diffs = {k: abs(new[k] - old[k]) for k in old}
    model_new, _ = load_policy(str(out / "policies" / entry["file"]))
    model_old, _ = load_policy(args.name)
    weights = max(float(np.max(np.abs(a.detach().numpy() - b.detach().numpy())))
                  for a, b in zip(model_new.policy.state_dict().values(),
                                  model_old.policy.state_dict().values(), strict=True))
    ok = all(d <= args.tolerance for d in diffs.values()) and done == shipped_steps
    report = {"name": args.name, "tolerance_m": args.tolerance, "shipped": old, "retrained": new,
              "abs_diff_m": diffs, "max_weight_diff": weights, "planned_steps": planned,
              "steps": done, "shipped_steps": shipped_steps,
              "wall_time_s": entry["wall_time_s"], "reproduced": ok}
    write_results(args.report_dir / f"{args.name}.json", report,
                  command=command_line("python tools/reproduce.py", argv))
    print(json.dumps(report, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
