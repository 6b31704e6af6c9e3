#!/usr/bin/env bash
# Train the shipped learned tuners: PPO and SAC, training seeds 0..4, with the hyperparameters of
# baselines/hyperparams/<algo>.yml, into baselines/policies/<algo>/seed<k>/. Only the final policy
# (policy.json, policy.pt: weights only), its VecNormalize statistics (vecnormalize.json), the
# config and the summaries are kept (checkpoints and TensorBoard logs are dropped to keep the
# repository small). Usage: bash scripts/train_policies.sh [algo ...]
set -euo pipefail
cd "$(dirname "$0")/.."
algos=("$@")
[ ${#algos[@]} -gt 0 ] || algos=(ppo sac)
for algo in "${algos[@]}"; do
  for seed in 0 1 2 3 4; do
    out="runs/shipped/$algo/seed$seed"
    odv-ilc train --algo "$algo" --seed "$seed" --out "$out" --no-progress --resume
    dest="baselines/policies/$algo/seed$seed"
    mkdir -p "$dest"
    cp "$out/policy.json" "$out/policy.pt" "$out/vecnormalize.json" "$out/config.json" "$out/summary.json" \
      "$out/eval.json" "$dest/"
  done
done
