"""Rewrite older runs' ``vecnormalize.pkl`` files as SB3's own ``VecNormalize`` saves.

    python scripts/convert_vecnormalize.py                 # every run under models/ppo/
    python scripts/convert_vecnormalize.py runs/ppo/paper/seed0 --check

Runs trained before this format wrote a plain dict of the normalizer's statistics, which
``VecNormalize.load(path, venv)`` cannot read. Each file is rewritten in place by
:func:`agents.training.convert_normalizer` (the run's ``config.yaml`` gives the observation
space), and only after checking, on the run's own model, that nothing changes: the
statistics are equal bit for bit, and the normalized observations and the deterministic
actions of 1,000 random observations are identical before and after. ``--check`` only
reports which files are in the old format (exit status 1 if any).
"""

from __future__ import annotations

import argparse
import copy
import pickle
import sys
from pathlib import Path

import numpy as np

from agents.training import (
    NORMALIZER_FIELDS,
    convert_normalizer,
    load_config,
    load_normalizer,
    read_normalizer,
)

MODELS = Path("models/ppo")
PAIRS = (("model.zip", "vecnormalize.pkl"), ("best_model.zip", "best_vecnormalize.pkl"))
"""Each model beside its normalizer, in a run folder."""


def same_state(a: dict, b: dict) -> bool:
    """Whether two :func:`read_normalizer` states are equal bit for bit."""
    for key in NORMALIZER_FIELDS:
        x, y = a[key], b[key]
        if key in ("obs_rms", "ret_rms"):
            if not (
                x.mean.dtype == y.mean.dtype
                and x.mean.tobytes() == y.mean.tobytes()
                and x.var.tobytes() == y.var.tobytes()
                and float(x.count).hex() == float(y.count).hex()
            ):
                return False
        elif x != y:
            return False
    return True


def behaviour(run: Path, model_name: str, norm_name: str, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normalized observations and the model's deterministic actions for ``obs``."""
    from stable_baselines3 import PPO

    normalize = load_normalizer(run / norm_name)
    normalized = obs if normalize is None else normalize(obs)
    actions, _ = PPO.load(run / model_name, device="cpu").predict(normalized, deterministic=True)
    return normalized, actions


def convert_run(run: Path) -> list[str]:
    """Convert the normalizers of one run folder; what was done, one line per file."""
    lines = []
    config = load_config(run / "config.yaml")
    for model_name, norm_name in PAIRS:
        path = run / norm_name
        if not path.is_file():
            continue
        before = copy.deepcopy(read_normalizer(path))
        dim = before["obs_rms"].mean.shape[0]
        obs = np.random.default_rng(0).uniform(-2.0, 2.0, (1000, dim)).astype(np.float32)
        norm_before, act_before = behaviour(run, model_name, norm_name, obs)
        if not convert_normalizer(path, config):
            lines.append(f"{path}: already a VecNormalize save")
            continue
        norm_after, act_after = behaviour(run, model_name, norm_name, obs)
        if not same_state(before, read_normalizer(path)):
            raise RuntimeError(f"{path}: the converted statistics differ from the original")
        if not (np.array_equal(norm_before, norm_after) and np.array_equal(act_before, act_after)):
            raise RuntimeError(f"{path}: the converted normalizer changes the agent's actions")
        lines.append(f"{path}: converted; statistics bit for bit, 1000 actions identical")
    return lines


def is_legacy(path: Path) -> bool:
    with open(path, "rb") as fh:
        return isinstance(pickle.load(fh), dict)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="*", help="run folders (default: every models/ppo/<set>/seed<k>)")
    parser.add_argument("--check", action="store_true", help="only list the files in the old format")
    args = parser.parse_args(argv)
    runs = [Path(r) for r in args.runs] or sorted(p.parent for p in MODELS.glob("*/seed*/config.yaml"))
    if args.check:
        files = [run / name for run in runs for _, name in PAIRS if (run / name).is_file()]
        legacy = [str(path) for path in files if is_legacy(path)]
        print("\n".join(legacy) or "every normalizer is a VecNormalize save")
        return 1 if legacy else 0
    for run in runs:
        for line in convert_run(run):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
