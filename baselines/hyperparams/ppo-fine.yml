# Benchmark v2, second round ("-fine" variants, docs/benchmark/protocol.md, Deviations): the first
# round's validation scores peaked at the first checkpoint (2 000 steps) and then drifted, so PPO
# fine-tunes from the centred start with a quarter of the exploration noise (log_std -1.6: std 0.2
# in action units) and a third of the learning rate; everything else as in ppo.yml.
ODV-ZPathILCTrack-v0:
  n_envs: 4
  n_timesteps: !!float 1.2e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_steps: 200
  batch_size: 100
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.6)"
