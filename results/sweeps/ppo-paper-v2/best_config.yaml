# Best trial 12 of sweep 'ppo-paper-v2': objective 0.8710, mean success 0.870 over training seeds [0, 1] at 400000 timesteps.
# Written by `scripts/sweep.py --report ppo-paper-v2`; n_timesteps is the base config's full budget.
meso_gym/PegInHole-v2:
  seed: 0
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
    uncertainty: paper
    init: wide
    record_trajectory: false
    jam: penalty
    jam_penalty: 26.140453889845666
    success_reward: 45.653414866175325
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -0.5
  learning_rate: 0.0004457018123055036
  n_steps: 256
  batch_size: 256
  n_epochs: 13
  gamma: 0.9261996899798643
  gae_lambda: 0.8844806071205625
  clip_range: 0.20893602526945823
  ent_coef: 0.0005071967932667692
evaluation:
  episodes: 100
  seed_start: 900000000
  freq: 50000
  env_kwargs:
    jam: fail
checkpoint:
  freq: 50000
init_from: models/ppo/paper/seed{seed}
