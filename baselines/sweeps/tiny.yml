# A smoke test of the machinery, not a result (two PPO trials of a few hundred steps, one episode
# per split, K = 3): `odv-ilc sweep tiny --out /tmp/tiny`, e.g. to check a cluster set-up.
kind: matrix
name: tiny
algos: [ppo]
seeds: [0, 1]
rules: []
total_timesteps: 128
n_envs: 1
checkpoint_freq: 64
hyperparams: {ppo: {n_steps: 32, batch_size: 32, n_epochs: 2}}
evaluation: {splits: {test: 1, paper: 1}, iterations: 3, seed: 1000, every: 64, episodes: 1, split: test}
resources: {cpu: 1}
