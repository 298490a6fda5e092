# PPO over the planner's primitives (agents/hybrid.py) on PegInHole-v2 (a jammed push ends
# the episode as a failure), trained from scratch under the `4x` set (every bound of the
# `paper` set times four) from the wide start: configs/ppo/hybrid-paper.yaml with the set
# changed and twice its budget (the wider set has more to learn). docs/hybrid.md explains
# it; the runs are in models/hybrid/4x/.
#   python scripts/train.py configs/ppo/hybrid-4x.yaml --seed 0 --out models/hybrid/4x/seed0
meso_gym/PegInHole-v2:
  seed: 0
  n_envs: 8
  n_timesteps: 400000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: false}
  env_wrapper: [{agents.hybrid.PrimitiveAction: {}}]
  env_kwargs: {uncertainty: 4x, init: wide, record_trajectory: false}
  policy_kwargs: {net_arch: [64, 64], log_std_init: -0.5}
  learning_rate: 3.0e-4
  n_steps: 64
  batch_size: 128
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
evaluation: {episodes: 100, seed_start: 900000000, freq: 10000}
checkpoint: {freq: 10000}
