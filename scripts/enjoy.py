"""Watch an agent: play one episode with ``render_mode="rgb_array"`` and write its frames to a file.

    python scripts/enjoy.py --agent planner:paper --uncertainty paper --init paper --seed 3 --out ep.gif
    python scripts/enjoy.py --agent ppo:runs/ppo/paper/seed0 --seed 3 --out ep.mp4   # needs [video]

The agent is any :func:`agents.load_agent` spec (a run folder of ``scripts/train.py``
too). The file holds the frame after ``reset`` and one after each push, so ``pushes + 1``
frames (:mod:`meso_gym.rendering` draws them), at ``--fps`` frames a second (the env's
``render_fps`` by default). A ``.gif`` needs only Pillow; an ``.mp4`` needs imageio with
ffmpeg (``pip install -e '.[video]'``). The episode is played as the benchmark plays it
(``agents.evaluation.episodes.run_episode``): the agent re-seeded by the episode seed where it
can be, ``episode_start`` at the first push, the deterministic policy.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from meso_gym.envs import ENV_ID

SUFFIXES = (".gif", ".mp4")
"""The files ``--out`` can write."""


@dataclass
class Args:
    agent: str
    """the agent spec (``agents.load_agent``): ``planner:paper``, ``ppo:paper``, ``ppo:<run folder>``..."""
    uncertainty: str
    """the uncertainty set the episode is played under"""
    init: str
    """the initial region (``meso_gym.task.INIT_REGIONS``)"""
    seed: int
    """the episode seed (``env.reset(seed=...)``)"""
    out: Path
    """the file to write, ``.gif`` or ``.mp4``"""
    fps: float | None
    """frames a second in the file (default: the env's ``render_fps``)"""


def parse_args(argv=None) -> Args:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agent", required=True)
    parser.add_argument("--uncertainty", default="paper")
    parser.add_argument("--init", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--fps", type=float, default=None)
    return Args(**vars(parser.parse_args(argv)))


def play_episode(agent, env: gym.Env, seed: int) -> tuple[list[np.ndarray], dict]:
    """The frames of one episode (after ``reset`` and after each push) and its last ``info``."""
    if hasattr(agent, "reset"):
        agent.reset(seed)
    obs, info = env.reset(seed=seed)
    frames = [env.render()]
    terminated = truncated = False
    first = True
    while not (terminated or truncated):
        action, _ = agent.predict(obs, episode_start=np.array([first]), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        frames.append(env.render())
        first = False
    return frames, info


def check_out(out: Path) -> None:
    """:raises ValueError: ``out`` is not a file this script writes."""
    if out.suffix.lower() not in SUFFIXES:
        raise ValueError(f"--out {str(out)!r}: the file must end in {' or '.join(SUFFIXES)}")


def write_frames(frames: list[np.ndarray], out: Path, fps: float) -> None:
    """Write RGB ``uint8`` frames to a ``.gif`` (Pillow) or an ``.mp4`` (imageio + ffmpeg).

    :raises ValueError: another suffix, or no frames.
    :raises ModuleNotFoundError: an ``.mp4`` without imageio (the message says what to install).
    """
    check_out(out)
    if not frames:
        raise ValueError("no frames to write")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(out, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
        return
    try:
        import imageio.v2 as imageio
    except ImportError as exc:
        raise ModuleNotFoundError(
            f"--out {str(out)!r}: writing an .mp4 needs imageio with ffmpeg, which is not installed: "
            "pip install -e '.[video]' (or write a .gif, which needs only Pillow)", name="imageio") from exc
    try:
        imageio.mimwrite(out, frames, fps=fps, macro_block_size=1)
    except (ImportError, RuntimeError) as exc:   # imageio without its ffmpeg plugin
        raise ModuleNotFoundError(
            f"--out {str(out)!r}: imageio could not write an .mp4 ({exc}); install its ffmpeg "
            "plugin: pip install -e '.[video]'", name="imageio_ffmpeg") from exc


def main(argv=None) -> int:
    args = parse_args(argv)
    from agents.registry import load_agent

    try:
        check_out(args.out)   # before the episode is played
        agent = load_agent(args.agent)
        env = gym.make(ENV_ID, uncertainty=args.uncertainty, init=args.init, render_mode="rgb_array")
    except (ValueError, KeyError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    frames, info = play_episode(agent, env, args.seed)
    env.close()
    fps = args.fps if args.fps is not None else env.metadata["render_fps"]
    try:
        write_frames(frames, args.out, fps)
    except (ValueError, ModuleNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    outcome = "success" if info["is_success"] else ("left the field of view" if not info["in_view"]
                                                     else "out of pushes")
    print(f"{args.agent} on {args.uncertainty}/{args.init} seed {args.seed}: {outcome} after "
          f"{info['pushes']} pushes; {len(frames)} frames at {fps:g} fps -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
