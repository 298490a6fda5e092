# Best trial 3 of sweep 'ppo-paper-short': objective 0.9408, mean success 0.940 over training seeds [0] at 400000 timesteps.
# Written by `scripts/sweep.py --report ppo-paper-short`; n_timesteps is the base config's full budget.
meso_gym/PegInHole-v1:
  seed: 0
  n_envs: 8
  n_timesteps: 1000000
  policy: MlpPolicy
  normalize:
    norm_obs: true
    norm_reward: false
  env_wrapper:
  - meso_gym.action_frames.GoalFrameAction:
      target_scale_um: 1000.0
  env_kwargs:
    uncertainty: paper
    init: wide
    record_trajectory: false
  policy_kwargs:
    net_arch:
    - 256
    - 256
    log_std_init: -1.4062108166427452
  learning_rate: 0.0004636756629195318
  n_steps: 256
  batch_size: 256
  n_epochs: 14
  gamma: 0.9907877698130818
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0011770749711585789
evaluation:
  episodes: 100
  seed_start: 900000000
  freq: 50000
checkpoint:
  freq: 50000
