meso_gym/PegInHole-v0:
  seed: 0
  n_envs: 8
  n_timesteps: 500000
  policy: MlpPolicy
  normalize: false
  env_wrapper:
  - meso_gym.wrappers.FlatBoxAction
  env_kwargs:
    uncertainty: paper
    init: paper
    record_trajectory: false
  n_steps: 256
  batch_size: 256
evaluation:
  episodes: 100
  seed_start: 900000000
  freq: 50000
checkpoint:
  freq: 100000
