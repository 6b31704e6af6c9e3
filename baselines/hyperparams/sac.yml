# SAC on the trial-to-trial environment, in rl-baselines3-zoo's format (keyed by env id).
ODV-ZPathILC-v0:
  n_envs: 2
  n_timesteps: !!float 1.5e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 1e-3
  buffer_size: 50000
  batch_size: 128
  learning_starts: 500
  gamma: 0.9
  tau: 0.02
  train_freq: 2
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[64, 64])"
