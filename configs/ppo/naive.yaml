# PPO as a new user would first run it (issue 8's reproduction): the flat Box codec over
# the native ranges, SB3's defaults otherwise, no normalization. Kept to diagnose why it
# fails (results/ppo/diagnosis.md); not a baseline of the benchmark.
meso_gym/PegInHole-v1:
  seed: 0
  n_envs: 8
  n_timesteps: 500000
  policy: MlpPolicy
  normalize: false
  env_wrapper: [meso_gym.wrappers.FlatBoxAction]
  env_kwargs: {uncertainty: paper, init: paper, record_trajectory: false}
  n_steps: 256
  batch_size: 256
evaluation: {episodes: 100, seed_start: 900000000, freq: 50000}
checkpoint: {freq: 100000}
