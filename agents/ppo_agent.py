"""Trained PPO policies as agents that take the env's native observation and return native actions.

A run folder written by :func:`agents.training.train` holds the config it was trained
with, the model and its observation normalizer. :class:`PPOAgent` rebuilds the action
codec of the config's wrapper (``GoalFrameAction``, ``FlatBoxAction`` or
``MultiDiscreteAction``), so ``predict(obs)`` takes the env's own observation, normalizes
it as in training, runs the policy and decodes its flat action into the native ``Dict``
action, exactly like :class:`agents.planner.PlannerAgent`. The policy sees the
observation only.

Committed runs live in ``models/ppo/<train_set>/seed<k>/``; ``models/ppo/<train_set>/best.json``
names the seed with the best held-out evaluation (written by ``scripts/select_models.py``).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import yaml

MODELS_DIR = Path(__file__).resolve().parent.parent / "models" / "ppo"
"""Where committed PPO runs live: ``models/ppo/<train_set>/seed<k>/``."""


def _codec_of(env):
    """The action codec of the outermost wrapper that has one."""
    while env is not None:
        codec = getattr(env, "codec", None)
        if codec is not None:
            return codec
        env = getattr(env, "env", None)
    return None


class PPOAgent:
    """``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.

    :param run_dir: a run folder of :func:`agents.training.train`.
    :param which: ``"best"`` (the best held-out evaluation during training) or ``"final"``.
    """

    def __init__(self, run_dir: str | os.PathLike, which: str = "best"):
        from stable_baselines3 import PPO

        from agents.training import load_config, load_normalizer, make_env

        run_dir = Path(run_dir)
        names = {
            "best": ("best_model.zip", "best_vecnormalize.pkl"),
            "final": ("model.zip", "vecnormalize.pkl"),
        }
        if which not in names:
            raise ValueError(f"which must be 'best' or 'final', got {which!r}")
        model_name, norm_name = names[which]
        if not (run_dir / model_name).is_file():
            raise FileNotFoundError(f"no {model_name} in {str(run_dir)!r}: not a finished training run")
        self.run_dir = run_dir
        self.config = load_config(yaml.safe_load((run_dir / "config.yaml").read_text()))
        env = make_env(self.config.env_id, self.config.env_kwargs, self.config.hyperparams.get("env_wrapper"))
        self.codec = _codec_of(env)
        env.close()
        if self.codec is None:
            raise ValueError(
                f"the config in {str(run_dir)!r} has no action wrapper with a codec; PPOAgent "
                "needs one to return native actions"
            )
        self.model = PPO.load(run_dir / model_name, device="cpu")
        self.normalize = load_normalizer(run_dir / norm_name)

    def _one(self, obs: np.ndarray, deterministic: bool):
        o = obs.astype(np.float32)[None]
        if self.normalize is not None:
            o = self.normalize(o)
        flat, _ = self.model.predict(o, deterministic=deterministic)
        flat = (
            np.clip(flat[0], self.codec.space.low, self.codec.space.high)
            if hasattr(self.codec.space, "low")
            else flat[0]
        )
        if getattr(self.codec, "needs_observation", False):
            return self.codec.decode(flat, obs)
        return self.codec.decode(flat)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """One native action per observation (a list of them for a batch), and ``state``."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim == 2:
            return [self._one(o, deterministic) for o in obs], state
        if obs.shape != (5,):
            raise ValueError(f"an observation has shape (5,) (or (n, 5) for a batch), got {obs.shape}")
        return self._one(obs, deterministic), state


def committed_seeds(train_set: str, models_dir: str | os.PathLike = MODELS_DIR) -> list[int]:
    """Seeds of the committed runs of ``train_set`` (those with a best model)."""
    folder = Path(models_dir) / train_set
    seeds = []
    if folder.is_dir():
        for sub in folder.iterdir():
            m = re.fullmatch(r"seed(\d+)", sub.name)
            if m and (sub / "best_model.zip").is_file():
                seeds.append(int(m.group(1)))
    return sorted(seeds)


def load_ppo_agent(
    train_set: str, seed: int | None = None, models_dir: str | os.PathLike = MODELS_DIR
) -> PPOAgent:
    """The committed PPO policy trained on ``train_set``: seed ``seed``, or the best seed
    (``best.json``) when ``seed`` is None.

    :raises FileNotFoundError: when no such model is committed.
    """
    folder = Path(models_dir) / train_set
    seeds = committed_seeds(train_set, models_dir)
    if not seeds:
        raise FileNotFoundError(
            f"no PPO model trained on {train_set!r} is committed (looked in "
            f"{str(folder)!r}); train one with scripts/train.py configs/ppo/{train_set}.yaml"
        )
    if seed is None:
        best = folder / "best.json"
        if not best.is_file():
            raise FileNotFoundError(
                f"{str(best)!r} is missing: run scripts/select_models.py to pick the best seed"
            )
        seed = int(json.loads(best.read_text())["seed"])
    if seed not in seeds:
        raise FileNotFoundError(f"no committed PPO run {train_set!r} seed {seed}; committed seeds: {seeds}")
    return PPOAgent(folder / f"seed{seed}")
