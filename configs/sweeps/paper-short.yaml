# The sweep we could afford in one session on 2 shared cores (issue 9 part 3): the
# `paper` set's config (wide start, goal-frame actions) tuned on a short budget, 400k
# steps and 1 training seed per trial, 8 trials, the most influential PPO keys. It ranks
# how fast each setting learns (the shipped config reaches ~40% at 400k and ~98% at
# ~800k); configs/sweeps/paper.yaml is the full study (2 seeds x 400k, 32 trials).
#   .venv/bin/python scripts/sweep.py configs/sweeps/paper-short.yaml
#   .venv/bin/python scripts/sweep.py --report ppo-paper-short
base: configs/ppo/paper.yaml
study: ppo-paper-short
n_trials: 8
n_timesteps: 400000
train_seeds: [0]
evaluation: {episodes: 50, freq: 100000}
objective: {return_weight: 1.0e-3, return_scale: 10.0}
sampler: {type: tpe, seed: 0, n_startup_trials: 4, multivariate: true}
pruner: {type: median, n_startup_trials: 3, n_warmup_evals: 2}
heartbeat: {interval_s: 60, grace_s: 300, max_retry: 2}
search_space:
  learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
  n_epochs: {type: int, low: 5, high: 20}
  gamma: {type: float, low: 0.95, high: 0.995}
  ent_coef: {type: float, low: 1.0e-6, high: 1.0e-2, log: true}
  policy_kwargs.log_std_init: {type: float, low: -1.5, high: 0.0}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [128, 128], [256, 256]]}
