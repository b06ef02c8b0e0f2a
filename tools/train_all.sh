#!/usr/bin/env bash
# Train every shipped policy in turn (each within its YAML's wall-time limit), on one core.
# Usage: tools/train_all.sh [algo ...]   (default: trpo ppo ppo_discrete td3 ddpg)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
algos=("$@")
[ ${#algos[@]} -gt 0 ] || algos=(trpo ppo ppo_discrete td3 ddpg)
mkdir -p runs/train
for algo in "${algos[@]}"; do
  echo "== $algo $(date -u +%FT%TZ)"
  .venv/bin/cdpr-train --algo "$algo" --no-progress 2>&1 | tee "runs/train/$algo.log"
done
