#!/usr/bin/env bash
# Train the shipped learned tuners of benchmark protocol v2 (docs/benchmark/protocol.md): PPO on
# ODV-ZPathILCTrack-v0, variants `shared`, `per-axis` and `shared-fine`, training seeds 0..4, with the
# hyperparameters of baselines/hyperparams/ppo.yml (ODV-ZPathILCTrack-v0 entry). The variants
# train side by side (one process each; `nice`). Each run keeps the checkpoint chosen on
# `validation` (best/); that policy, its statistics, config, summary and eval.json go to
# baselines/policies/ppo-<variant>/seed<k>/ (checkpoints and TensorBoard logs stay in runs/).
# A name with the suffix -fine (e.g. shared-fine) trains that variant with ppo-fine.yml's
# hyperparameters (the second round, protocol Deviations) into ppo-<variant>-fine/.
# Usage: bash scripts/train_policies.sh [variant ...]    (default: shared per-axis shared-fine)
set -euo pipefail
cd "$(dirname "$0")/.."
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(shared per-axis shared-fine)
STEPS="${STEPS:-12000}"
lane() {
  local variant="$1" action="$1" hp=()
  if [[ "$variant" == *-fine ]]; then action="${variant%-fine}"; hp=(--hyperparams baselines/hyperparams/ppo-fine.yml); fi
  for seed in 0 1 2 3 4; do
    out="runs/v2/ppo-$variant/seed$seed"
    # --vec-env dummy: the variants already train side by side, one process (one core) each
    nice -n 5 odv-ilc train --algo ppo --variant "$action" "${hp[@]}" --vec-env dummy --seed "$seed" --total-timesteps "$STEPS" \
      --eval-freq 2000 --eval-episodes 9 --checkpoint-freq 4000 --out "$out" --no-progress --resume
    dest="baselines/policies/ppo-$variant/seed$seed"
    rm -rf "$dest.tmp" && mkdir -p "$dest.tmp"
    cp "$out/best/policy.json" "$out/best/policy.pt" "$out/best/vecnormalize.json" "$dest.tmp/"
    cp "$out/config.json" "$out/summary.json" "$out/eval.json" "$dest.tmp/"
    rm -rf "$dest" && mv "$dest.tmp" "$dest"
  done
}
pids=()
for variant in "${variants[@]}"; do
  lane "$variant" > "runs/v2-train-$variant.log" 2>&1 &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
exit $status
