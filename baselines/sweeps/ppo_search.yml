# A hyperparameter search of PPO with Ray Tune's Optuna searcher: `odv-ilc sweep ppo_search`.
# Each trial trains PPO (seed 0) with the zoo YAML's hyperparameters, the sampled ones replacing
# theirs, and reports the benchmark's AUC (mean σ_i/σ_0 over iterations 1..K; lower is better) on
# `evaluation.split` as it trains; the search minimises the last report (the final evaluation).
# The objective is measured on `train` scenarios 0..9 so that the `test` rows stay held out: picking
# hyperparameters by their test AUC would make the winner's test row optimistic.
kind: search
name: ppo_search
algo: ppo
seed: 0
num_samples: 16
search_seed: 0                      # Optuna's sampler seed
total_timesteps: 20000
space:
  learning_rate: {loguniform: [1.0e-5, 1.0e-3]}
  n_steps: {choice: [64, 128, 256, 512]}
  gamma: {uniform: [0.8, 0.99]}
  ent_coef: {uniform: [0.0, 0.01]}
# hyperparams: {n_epochs: 10}       # fixed overrides of the zoo YAML for every trial
evaluation:
  splits: {train: 10, test: 20, paper: 5}
  iterations: 10
  seed: 1000
  every: 2000
  episodes: 10
  split: train
resources: {cpu: 1}
