# Tune PPO on the `paper` uncertainty set (base configs/ppo/paper.yaml: its wide start,
# goal-frame actions), issue 9 part 3, for the PPO issue's targets. Each trial trains 2
# seeds for 400k steps and is scored on 100 held-out evaluation episodes per seed; poor
# trials are pruned from the third evaluation (100k steps) on. A short check here (2
# trials x 2 seeds x 16k steps, 20 episodes) ran at ~1,500 steps/s per worker process,
# evaluation included: a 400k run is ~5-8 core-minutes, a trial ~10-15, the study at
# most ~5-8 core-hours (less with pruning).
# env_kwargs.success_reward is searched too, so returns (the tie-break) differ in scale
# between trials; success rates do not.
#   .venv/bin/python scripts/sweep.py configs/sweeps/paper.yaml --storage URL --create
#   .venv/bin/python scripts/sweep.py configs/sweeps/paper.yaml --storage URL   # each worker
#   .venv/bin/python scripts/sweep.py --report ppo-paper --storage URL
# On one machine leave out --storage (and --create): workers share runs/sweeps/ppo-paper/optuna.journal.
base: configs/ppo/paper.yaml
study: ppo-paper
n_trials: 32
n_timesteps: 400000
train_seeds: [0, 1]
evaluation: {episodes: 100, freq: 50000}
objective: {return_weight: 1.0e-3, return_scale: 10.0}
sampler: {type: tpe, seed: 0, n_startup_trials: 8, multivariate: true}
pruner: {type: median, n_startup_trials: 5, n_warmup_evals: 2}
heartbeat: {interval_s: 60, grace_s: 300, max_retry: 2}
search_space:
  learning_rate: {type: float, low: 5.0e-5, high: 2.0e-3, log: true}
  n_steps: {type: categorical, choices: [128, 256, 512]}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  n_epochs: {type: int, low: 4, high: 20}
  gamma: {type: float, low: 0.9, high: 0.995}
  gae_lambda: {type: float, low: 0.8, high: 0.99}
  clip_range: {type: float, low: 0.1, high: 0.3}
  ent_coef: {type: float, low: 1.0e-6, high: 1.0e-2, log: true}
  policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [128, 128], [256, 256]]}
  policy_kwargs.log_std_init: {type: float, low: -1.5, high: 0.0}
  env_kwargs.success_reward: {type: float, low: 5.0, high: 50.0}
