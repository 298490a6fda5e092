# A tiny sweep for the tests: trials of a few seconds (2,048 steps, 5 evaluation episodes).
#   .venv/bin/python scripts/sweep.py configs/sweeps/smoke.yaml
base: configs/ppo/smoke.yaml
study: smoke
n_trials: 4
n_timesteps: 2048
train_seeds: [0]
evaluation: {episodes: 5, freq: 1024}
objective: {return_weight: 1.0e-3, return_scale: 10.0}
sampler: {type: random, seed: 0}
pruner: {type: median, n_startup_trials: 2, n_warmup_evals: 0}
heartbeat: {interval_s: 60, grace_s: 180, max_retry: 3}
search_space:
  learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
  gamma: {type: float, low: 0.9, high: 0.99}
  policy_kwargs.net_arch: {type: categorical, choices: [[16, 16], [32, 32]]}
