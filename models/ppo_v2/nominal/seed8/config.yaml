meso_gym/PegInHole-v2:
  seed: 8
  n_envs: 8
  n_timesteps: 400000
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: false
  env_wrapper:
  - meso_gym.action_frames.GoalFrameAction:
      target_scale_um: 1000.0
  env_kwargs:
    uncertainty: nominal
    init: wide
    record_trajectory: false
    jam: penalty
    jam_penalty: 10.0
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -0.5
  learning_rate: 0.0001
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
evaluation:
  episodes: 100
  seed_start: 900000000
  freq: 50000
  env_kwargs:
    jam: fail
checkpoint:
  freq: 50000
init_from: models/ppo/nominal/seed{seed}
