"""Pushes per second of the vector envs in every action format, by default and with trajectories.

Issue 26: the vector forms keep no trajectories by default (``record_trajectory=False``),
and then step through the batched array step (``compiled_pushes``) whatever the action format.
This times, for each vector form and action format, the sub-env pushes per second with
the default arguments and with ``record_trajectory=True`` (the default before issue 26),
under uniform random actions, autoresets included. It prints a Markdown table; nothing
is written.

    .venv/bin/python scripts/benchmark_vector_formats.py --num-envs 64 --steps 20
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, fields

import numpy as np

import meso_gym  # noqa: F401  (registers the env)
from meso_gym.action_frames import GoalFrameCodec
from meso_gym.envs.vector import PegInHoleVecEnv, PegInHoleVectorEnv


@dataclass
class Args:
    num_envs: int = 256
    """sub-envs of each vector env"""
    steps: int = 20
    """vector steps timed (each one push per sub-env, or its autoreset)"""
    warmup: int = 3
    """vector steps before the timing (compilation, caches)"""
    uncertainty: str = "paper"
    """uncertainty set"""
    seed: int = 0
    """seed of the envs and the actions"""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


def time_steps(step, sample, args: Args) -> float:
    """Sub-env pushes per second of ``args.steps`` calls of ``step(sample())``."""
    actions = [sample() for _ in range(args.warmup + args.steps)]
    for action in actions[:args.warmup]:
        step(action)
    start = time.perf_counter()
    for action in actions[args.warmup:]:
        step(action)
    return args.steps * args.num_envs / (time.perf_counter() - start)


def time_sb3(action_format, record_trajectory: bool | None, args: Args) -> tuple[float, bool]:
    """Pushes/s of ``PegInHoleVecEnv`` and whether it took the fast path."""
    kwargs = {} if record_trajectory is None else {"record_trajectory": record_trajectory}
    vec = PegInHoleVecEnv(num_envs=args.num_envs, action_format=action_format,
                          uncertainty=args.uncertainty, **kwargs)
    vec.seed(args.seed)
    vec.action_space.seed(args.seed)
    vec.reset()

    def step(actions):
        vec.step_async(actions)
        vec.step_wait()

    def sample():
        return np.stack([vec.action_space.sample() for _ in range(args.num_envs)])

    return time_steps(step, sample, args), vec.compiled_pushes


def time_gymnasium(record_trajectory: bool | None, args: Args) -> tuple[float, bool]:
    """Pushes/s of ``PegInHoleVectorEnv`` (native ``Dict`` actions) and whether it took the fast path."""
    kwargs = {} if record_trajectory is None else {"record_trajectory": record_trajectory}
    vec = PegInHoleVectorEnv(num_envs=args.num_envs, uncertainty=args.uncertainty, **kwargs)
    vec.reset(seed=args.seed)
    vec.action_space.seed(args.seed)
    return time_steps(vec.step, vec.action_space.sample, args), vec.compiled_pushes


def main() -> None:
    args = parse_args()
    print(f"{args.num_envs} sub-envs, {args.steps} timed steps, uncertainty {args.uncertainty!r}\n")
    print("| vector env | action format | default: pushes/s (fast path) "
          "| record_trajectory=True: pushes/s (fast path) |")
    print("|---|---|---|---|")
    rows = [("PegInHoleVecEnv", name, lambda record, fmt=fmt: time_sb3(fmt, record, args))
            for name, fmt in (("box", "box"), ("multidiscrete", "multidiscrete"),
                              ("GoalFrameCodec", GoalFrameCodec()))]
    rows.append(("PegInHoleVectorEnv", "native Dict", lambda record: time_gymnasium(record, args)))
    for env_name, format_name, timed in rows:
        cells = [f"{rate:,.0f} ({fast})" for rate, fast in (timed(None), timed(True))]
        print(f"| {env_name} | {format_name} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
