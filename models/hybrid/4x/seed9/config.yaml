meso_gym/PegInHole-v2:
  seed: 9
  n_envs: 8
  n_timesteps: 400000
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: false
  env_wrapper:
  - agents.hybrid.PrimitiveAction: {}
  env_kwargs:
    uncertainty: 4x
    init: wide
    record_trajectory: false
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -0.5
  learning_rate: 0.0003
  n_steps: 64
  batch_size: 128
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
evaluation:
  episodes: 100
  seed_start: 900000000
  freq: 10000
checkpoint:
  freq: 10000
