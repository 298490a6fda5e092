# A few-second PPO run for the tests (tests/test_training.py) and the sweep smoke config.
meso_gym/PegInHole-v1:
  seed: 0
  n_envs: 2
  n_timesteps: 2048
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  env_wrapper: [{meso_gym.action_frames.GoalFrameAction: {}}]
  env_kwargs: {uncertainty: paper, init: paper, record_trajectory: false}
  policy_kwargs: {net_arch: [16, 16]}
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 128
  n_epochs: 2
  gamma: 0.95
evaluation: {episodes: 5, seed_start: 900000000, freq: 1024}
checkpoint: {freq: 1024}
