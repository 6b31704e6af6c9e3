# The benchmark matrix on Ray Tune: `odv-ilc sweep matrix` (or this file's path).
# One trial per rule-based tuner (evaluation only) and one per (algo, training seed), which trains
# with baselines/hyperparams/<algo>.yml and is then evaluated as the v1 (single-split) benchmark
# (baselines.benchmark) evaluates: the same scenarios, noise seeds and K, so its table compares with
# that benchmark's row by row. `odv-ilc benchmark` is benchmark v2 and refuses the runs; the v1 path,
# `odv-ilc benchmark --env ODV-ZPathILC-v0 --policies <out>/runs`, re-evaluates them (split `custom`).
kind: matrix
name: matrix
algos: [ppo, sac]
seeds: [0, 1, 2, 3, 4]
rules: [pi-only, pi-ff, paper, adaptive, design, best-constant, plain-update]
# total_timesteps: 40000            # default: the zoo YAML's n_timesteps
# n_envs: 2                         # default: the zoo YAML's n_envs (stepped inside the trial)
# hyperparams: {ppo: {n_steps: 256}}  # per-algo overrides of the zoo YAML
evaluation:
  splits: {test: 20, paper: 5}      # final evaluation: episodes per split (the benchmark's defaults)
  iterations: 10                    # K, updates per episode
  seed: 1000                        # episode e: reset(seed=seed + e)
  every: 2000                       # report to Tune every N training steps ...
  episodes: 5                       # ... evaluated on this many episodes of periodic_split (default validation, never test)
  split: test                       # the split of each trial's final metric: a matrix chooses nothing by it
resources: {cpu: 1}                 # per trial
# num_cpus: 2                       # local Ray only (default: all cores); ignored with --address
# max_concurrent_trials: 4
