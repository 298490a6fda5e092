"""``scripts/benchmark_env.py``: the timing of the project's training run (its bookkeeping,
on one short rollout) and the options that make a run small."""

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


def test_the_default_options_are_the_committed_run():
    args = benchmark_env.parse_args([])
    assert args == benchmark_env.Args() and not args.smoke
    assert (args.ppo_rollout, args.ppo_rounds, args.torch_threads) == (2048, 6, 0)
    kinds = benchmark_env.ppo_vecenv_kinds(args)
    assert list(kinds) == ["PegInHoleVecEnv (batched), 8 envs", "PegInHoleVecEnv (batched, ODE), 8 envs",
                           "PegInHoleVecEnv (batched), 64 envs", "PegInHoleVecEnv (batched, ODE), 64 envs",
                           "PegInHoleVecEnv (batched, goal-frame codec: the training set-up), 8 envs",
                           "DummyVecEnv, 8 envs", "SubprocVecEnv, 8 envs"]
    assert [n for n, _ in kinds.values()] == [8, 8, 64, 64, 8, 8, 8]
    assert benchmark_env._ppo_settings("sb3-default", 8) == {"n_steps": 256}
    assert benchmark_env._ppo_settings("sb3-default", 64, args.ppo_rollout) == {"n_steps": 32}


def test_smoke_sets_every_size_to_its_smallest_and_given_options_win():
    args = benchmark_env.parse_args(["--smoke"])
    for name, value in benchmark_env.SMOKE.items():
        assert getattr(args, name) == value, name
    assert args.out != benchmark_env.Args.out  # not over the committed results
    assert list(benchmark_env.ppo_vecenv_kinds(args)) == [
        "PegInHoleVecEnv (batched), 2 envs",
        "PegInHoleVecEnv (batched, goal-frame codec: the training set-up), 2 envs", "SubprocVecEnv, 2 envs"]
    mine = benchmark_env.parse_args(["--smoke", "--ppo-kinds", "subproc", "dummy", "--rounds", "2",
                                     "--out", "x.json"])
    assert (mine.ppo_kinds, mine.rounds, mine.out, mine.steps) == (("subproc", "dummy"), 2, "x.json", 16)
    kwargs = benchmark_env._ppo_settings("project", 2, args.ppo_rollout)
    assert kwargs["n_steps"] == 32 and kwargs["batch_size"] == 64  # the minibatch fits the rollout


def test_one_vector_env_is_timed_once_and_unknown_kinds_are_refused():
    same = benchmark_env.Args(num_envs=2, ppo_big_envs=2, ppo_kinds=("batched", "batched-big"))
    assert list(benchmark_env.ppo_vecenv_kinds(same)) == ["PegInHoleVecEnv (batched), 2 envs"]
    with pytest.raises(SystemExit):
        benchmark_env.parse_args(["--ppo-kinds", "batched", "gpu"])
