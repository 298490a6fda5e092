"""Environment steps per second: the single env, the vector envs, and a PPO update.

Writes ``results/benchmark_env.json`` (with the command that produced it). The target of
the environment issue: one env step costs no more than stable-baselines3's PPO update
costs per sample, so the simulator is not what limits training.

    .venv/bin/python scripts/benchmark_env.py
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from meso_gym.envs import ENV_ID
from meso_gym.envs.vector import PegInHoleVecEnv
from meso_gym.wrappers import FlatBoxAction


@dataclass
class Args:
    steps: int = 5000
    """env steps timed for each env kind"""
    num_envs: int = 8
    """sub-envs of the vector envs"""
    uncertainty: str = "paper"
    """uncertainty set"""
    ppo_n_steps: int = 2048
    """PPO rollout length (samples per update), SB3's default"""
    seed: int = 0
    """seed of the envs and actions"""
    rounds: int = 5
    """alternating rounds of the single-env and PPO-update timings (medians are reported:
    the two share a 2-core machine, and one round alone varies by ±15 %)"""
    out: str = "results/benchmark_env.json"
    """where the results go"""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


def time_single(args: Args) -> float:
    """Steps/s of ``gym.make`` (with its default wrappers) under random native actions."""
    env = gym.make(ENV_ID, uncertainty=args.uncertainty)
    env.action_space.seed(args.seed)
    actions = [env.action_space.sample() for _ in range(args.steps)]
    env.reset(seed=args.seed)
    start = time.perf_counter()
    for action in tqdm(actions, desc="single env", leave=False):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return args.steps / (time.perf_counter() - start)


def time_vector(args: Args) -> float:
    """Env steps/s (sub-env steps) of ``gym.make_vec``."""
    envs = gym.make_vec(ENV_ID, num_envs=args.num_envs, uncertainty=args.uncertainty)
    envs.action_space.seed(args.seed)
    n = max(args.steps // args.num_envs, 1)
    actions = [envs.action_space.sample() for _ in range(n)]
    envs.reset(seed=args.seed)
    start = time.perf_counter()
    for action in tqdm(actions, desc="gymnasium vector env", leave=False):
        envs.step(action)
    return n * args.num_envs / (time.perf_counter() - start)


def time_sb3_vecenv(args: Args) -> float:
    """Env steps/s of the stable-baselines3 ``VecEnv`` (flat Box actions)."""
    envs = PegInHoleVecEnv(num_envs=args.num_envs, uncertainty=args.uncertainty)
    envs.action_space.seed(args.seed)
    n = max(args.steps // args.num_envs, 1)
    actions = [np.stack([envs.action_space.sample() for _ in range(args.num_envs)]) for _ in range(n)]
    envs.seed(args.seed)
    envs.reset()
    start = time.perf_counter()
    for action in tqdm(actions, desc="SB3 VecEnv", leave=False):
        envs.step(action)
    return n * args.num_envs / (time.perf_counter() - start)


def make_ppo(args: Args):
    """A PPO model (SB3 defaults: 10 epochs, minibatch 64, MlpPolicy, CPU) after one
    collection + update, and the seconds per sample of the collection."""
    env = DummyVecEnv([lambda: FlatBoxAction(gym.make(ENV_ID, uncertainty=args.uncertainty))])
    model = PPO("MlpPolicy", env, n_steps=args.ppo_n_steps, seed=args.seed, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=args.ppo_n_steps)
    learn_s = time.perf_counter() - start
    return model, (learn_s - time_ppo_update(model, args)) / args.ppo_n_steps


def time_ppo_update(model, args: Args) -> float:
    """Seconds of one PPO update on the model's rollout buffer (``ppo_n_steps`` samples)."""
    start = time.perf_counter()
    model.train()
    return time.perf_counter() - start


def main() -> None:
    args = parse_args()
    torch.set_num_threads(max(os.cpu_count() or 1, 1))
    model, collect_s = make_ppo(args)
    singles, updates = [], []
    for _ in tqdm(range(args.rounds), desc="rounds (single env, PPO update)", leave=False):
        singles.append(time_single(args))
        updates.append(time_ppo_update(model, args) / args.ppo_n_steps)
    single = float(np.median(singles))
    ppo = {"update_s_per_sample": float(np.median(updates)), "collect_s_per_sample": collect_s}
    vector = time_vector(args)
    sb3_vec = time_sb3_vecenv(args)
    results = {
        "command": "python " + shlex.join(sys.argv),
        "args": asdict(args),
        "single_env_steps_per_s": single,
        "single_env_steps_per_s_rounds": singles,
        "ppo_update_s_per_sample_rounds": updates,
        "gymnasium_vector_env_steps_per_s": vector,
        "sb3_vecenv_steps_per_s": sb3_vec,
        "single_env_s_per_step": 1.0 / single,
        "ppo_update_s_per_sample": ppo["update_s_per_sample"],
        "ppo_update_samples_per_s": 1.0 / ppo["update_s_per_sample"],
        "ppo_collect_s_per_sample": ppo["collect_s_per_sample"],
        "env_step_over_ppo_update_per_sample": (1.0 / single) / ppo["update_s_per_sample"],
        "target_met": (1.0 / single) <= ppo["update_s_per_sample"],
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "numpy": np.__version__, "gymnasium": gym.__version__,
                    "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"single env            {single:9.0f} steps/s  ({1e3 / single:.3f} ms/step)")
    print(f"gymnasium vector env  {vector:9.0f} steps/s  ({args.num_envs} envs)")
    print(f"SB3 VecEnv            {sb3_vec:9.0f} steps/s  ({args.num_envs} envs)")
    print(f"PPO update            {1.0 / ppo['update_s_per_sample']:9.0f} samples/s "
          f"({1e3 * ppo['update_s_per_sample']:.3f} ms/sample)")
    print(f"env step / PPO update per sample = {results['env_step_over_ppo_update_per_sample']:.2f} "
          f"(target <= 1: {'met' if results['target_met'] else 'NOT met'}); wrote {out}")


if __name__ == "__main__":
    main()
