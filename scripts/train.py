"""Train PPO on meso_gym from an RL Zoo-shaped config (see ``agents/training.py``).

    python scripts/train.py configs/ppo/paper.yaml --seed 0 --out models/ppo/paper/seed0
    python scripts/train.py configs/ppo/paper.yaml --seed 0 --out models/ppo/paper/seed0 --resume

The run folder holds the config as run, tensorboard events (``tensorboard --logdir``),
checkpoints, the final and best models with their observation normalizers, the held-out
evaluations, ``summary.json`` and ``curve.png``. ``--resume`` continues a killed run from
its last checkpoint to the same total steps.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from agents.training import load_config, train


@dataclass
class Args:
    config: str
    """the training config (``configs/ppo/<set>.yaml``)"""
    seed: int | None
    """training seed (default: the config's ``seed``)"""
    out: str | None
    """run folder (default: ``runs/ppo/<config name>/seed<seed>``)"""
    resume: bool
    """continue the run in ``--out`` from its last checkpoint"""
    n_timesteps: int | None
    """override the config's ``n_timesteps``"""
    no_progress: bool
    """no progress bar"""


def parse_args(argv=None) -> Args:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("config")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--out", default=None)
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--n-timesteps", type=int, default=None)
    parser.add_argument("--no-progress", action="store_true")
    return Args(**vars(parser.parse_args(argv)))


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        config = load_config(args.config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seed = config.seed if args.seed is None else args.seed
    out = Path(args.out) if args.out else Path("runs/ppo") / Path(args.config).stem / f"seed{seed}"
    try:
        summary = train(
            config,
            out_dir=out,
            seed=args.seed,
            resume=args.resume,
            n_timesteps=args.n_timesteps,
            progress=not args.no_progress,
        )
    except (FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"\ninterrupted; continue with: python scripts/train.py {args.config} --out {out} --resume",
            file=sys.stderr,
        )
        return 130
    print(
        json.dumps(
            {
                k: summary[k]
                for k in (
                    "out_dir",
                    "timesteps",
                    "wall_s",
                    "success_rate",
                    "mean_return",
                    "best_success_rate",
                )
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
