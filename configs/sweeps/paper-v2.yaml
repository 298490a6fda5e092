# Tune the v2 fine-tune of PPO under the `paper` set (base configs/ppo/paper-v2.yaml: each
# v1 seed's run fine-tuned on PegInHole-v2 with each jam charged, evaluated with jams
# failing), the fair-comparison issue's sweep. Each trial fine-tunes train seeds 0 and 1 for
# 400k steps and is scored on 100 held-out episodes per seed (jams failing); poor trials are
# pruned from the third evaluation (100k steps) on. The policy's shape (net_arch,
# log_std_init) is the v1 run's and is not searched; the jam penalty and the success reward
# are. Two workers on two cores, one numba thread each:
#   NUMBA_NUM_THREADS=1 .venv/bin/python scripts/sweep.py configs/sweeps/paper-v2.yaml   # each worker
#   .venv/bin/python scripts/sweep.py --report ppo-paper-v2
base: configs/ppo/paper-v2.yaml
study: ppo-paper-v2
n_trials: 32
n_timesteps: 400000
train_seeds: [0, 1]
evaluation: {episodes: 100, freq: 50000}
objective: {return_weight: 1.0e-3, return_scale: 10.0}
sampler: {type: tpe, seed: 0, n_startup_trials: 8, multivariate: true}
pruner: {type: median, n_startup_trials: 5, n_warmup_evals: 2}
heartbeat: {interval_s: 60, grace_s: 300, max_retry: 2}
search_space:
  learning_rate: {type: float, low: 2.0e-5, high: 1.0e-3, log: true}
  n_steps: {type: categorical, choices: [128, 256, 512]}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  n_epochs: {type: int, low: 4, high: 20}
  gamma: {type: float, low: 0.9, high: 0.995}
  gae_lambda: {type: float, low: 0.8, high: 0.99}
  clip_range: {type: float, low: 0.1, high: 0.3}
  ent_coef: {type: float, low: 1.0e-6, high: 1.0e-2, log: true}
  env_kwargs.jam_penalty: {type: float, low: 1.0, high: 50.0, log: true}
  env_kwargs.success_reward: {type: float, low: 5.0, high: 50.0}
