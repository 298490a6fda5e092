"""``scripts/benchmark_env.py``'s timing of the project's training run: its bookkeeping,
on one short rollout."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from stable_baselines3.common.vec_env import VecNormalize

from agents import training
from meso_gym.envs.vector import PegInHoleVecEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import benchmark_env  # noqa: E402


def test_the_training_run_timing_counts_every_frame_and_the_evaluation_env():
    originals = (PegInHoleVecEnv.step_wait, PegInHoleVecEnv.reset, VecNormalize.step_wait,
                 training.evaluate_policy_episodes)
    run = benchmark_env.time_training(benchmark_env.Args(train_steps=512))
    assert run["config"] == "configs/ppo/paper.yaml" and run["n_envs"] == 8
    assert run["timesteps"] == 2048  # PPO takes whole rollouts: 256 steps of 8 sub-envs
    assert run["eval_frames"] >= 200  # the evaluations at the start and at the end, 100 episodes each
    assert 0.0 < run["env_share_of_wall"] < run["env_share_with_evaluation"] < 1.0
    env_s = run["train_env_s"] + run["eval_env_s"]
    assert run["env_with_evaluation_us_per_frame"] == pytest.approx(1e6 * env_s / 2048)
    assert run["other_us_per_frame"] == pytest.approx(1e6 * (run["wall_s"] - env_s) / 2048)
    assert run["env_budget_us_per_frame"] == pytest.approx(run["other_us_per_frame"] / 9.0)
    assert run["normalize_s"] > 0.0
    assert (PegInHoleVecEnv.step_wait, PegInHoleVecEnv.reset, VecNormalize.step_wait,
            training.evaluate_policy_episodes) == originals  # the timers are taken off again


def test_no_training_run_is_timed_with_zero_steps():
    assert benchmark_env.time_training(benchmark_env.Args(train_steps=0)) is None
