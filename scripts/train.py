"""Train PPO on meso_gym from an RL Zoo-shaped config (see ``agents/training/__init__.py``).

    python scripts/train.py configs/ppo/paper.yaml --seed 0 --out models/ppo/paper/seed0
    python scripts/train.py configs/ppo/paper.yaml --seed 0 --out models/ppo/paper/seed0 --resume
    python scripts/train.py configs/ppo/smoke.yaml --out /tmp/run --n-timesteps 4096

The run folder holds the config as run, tensorboard events (``tensorboard --logdir``),
checkpoints, the final and best models with their observation normalizers (SB3's own
``VecNormalize`` saves), the held-out evaluations, ``summary.json`` and ``curve.png``.
Ctrl-C, ``kill -INT`` and ``kill -TERM`` stop a run with exit status 130 and print the
command that continues it; ``--resume`` continues it from its last checkpoint to the same
total steps, or starts it afresh when it stopped before its first checkpoint.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import sys
from dataclasses import dataclass, fields
from pathlib import Path

from agents.signals import handle_stop_signals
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
    """continue the run in ``--out`` as it was started (its config.yaml): from its last
    checkpoint, or afresh when it stopped before its first"""
    n_timesteps: int | None
    """total environment steps, overriding the config's ``n_timesteps`` (also with ``--resume``)"""
    no_progress: bool
    """no progress bar"""


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass, on one line (the ``--help`` text)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for field_node, doc in zip(body, body[1:], strict=False):
        if (
            isinstance(field_node, ast.AnnAssign)
            and isinstance(doc, ast.Expr)
            and isinstance(doc.value, ast.Constant)
            and isinstance(doc.value.value, str)
        ):
            docs[field_node.target.id] = " ".join(doc.value.value.replace("``", "").split())
    missing = [f.name for f in fields(cls) if f.name not in docs]
    if missing:
        raise RuntimeError(f"{cls.__name__} fields without a docstring: {missing}")
    return docs


def parse_args(argv=None) -> Args:
    helps = field_docs(Args)
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("config", help=helps["config"])
    parser.add_argument("--seed", type=int, default=None, help=helps["seed"])
    parser.add_argument("--out", default=None, help=helps["out"])
    parser.add_argument("--resume", action="store_true", help=helps["resume"])
    parser.add_argument("--n-timesteps", type=int, default=None, help=helps["n_timesteps"])
    parser.add_argument("--no-progress", action="store_true", help=helps["no_progress"])
    return Args(**vars(parser.parse_args(argv)))


def main(argv=None) -> int:
    args = parse_args(argv)
    handle_stop_signals()  # Ctrl-C, kill -INT and kill -TERM stop the run, resumable
    try:
        config = load_config(args.config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    seed = config.seed if args.seed is None else args.seed
    out = Path(args.out) if args.out else Path("runs/ppo") / Path(args.config).stem / f"seed{seed}"
    if args.resume and not (out / "checkpoints" / "state.json").is_file():
        print(f"no checkpoint in {out} yet: starting the run afresh", file=sys.stderr)
    resume_cmd = " ".join(
        ["python scripts/train.py", args.config, "--out", str(out), "--resume"]
        + (["--seed", str(args.seed)] if args.seed is not None else [])
        + (["--n-timesteps", str(args.n_timesteps)] if args.n_timesteps is not None else [])
    )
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
        print(f"\ninterrupted; continue with: {resume_cmd}", file=sys.stderr)
        return 130
    keys = ("out_dir", "timesteps", "wall_s", "success_rate", "mean_return", "best_success_rate")
    print(json.dumps({k: summary[k] for k in keys}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
