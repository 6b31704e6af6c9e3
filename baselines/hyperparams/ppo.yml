# PPO on the trial-to-trial environment, in rl-baselines3-zoo's format (keyed by env id), so that
# `python -m rl_zoo3.train --algo ppo --env ODV-ZPathILC-v0 --gym-packages odv_env -conf baselines/hyperparams/ppo.yml`
# reads it too. An episode is 10 ILC iterations, so rollouts are short and the discount is low.
ODV-ZPathILC-v0:
  n_envs: 2
  n_timesteps: !!float 4e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_steps: 256
  batch_size: 128
  n_epochs: 10
  gamma: 0.9
  gae_lambda: 0.95
  learning_rate: !!float 2e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-0.5)"
# Benchmark protocol v2 (docs/benchmark/protocol.md): the track env, K drawn in [5, 50] per episode,
# reward rho_{i-1} - rho_i so the undiscounted return is 1 - final score: discount 1 (gamma: 1.0) and
# GAE over whole episodes. Budget and checkpoint are chosen on `validation` (eval.json, best/).
ODV-ZPathILCTrack-v0:
  n_envs: 4
  n_timesteps: !!float 2.4e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_steps: 200
  batch_size: 100
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"
