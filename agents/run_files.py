"""What a training run's folder holds, and how to read it.

:func:`agents.training.train` writes a run folder::

    config.yaml          the config as run (seed filled in; agents.config.load_config reads it)
    tb/                  tensorboard events: rollout/*, train/* (one per update, at its
                         step), eval/* (success_rate, ...)
    evaluations.jsonl    one line per periodic evaluation
    checkpoints/         the latest checkpoint (model, normalizer, state) for --resume
    model.zip            final model;  vecnormalize.pkl   its normalizer (VecNormalize.save)
    best_model.zip       best by eval/success_rate;  best_vecnormalize.pkl
    best_episodes.json   the best evaluation's episodes
    summary.json         final and best evaluation, timesteps, wall time
    curve.png            the learning curve, rendered from the event files

Reading one back needs the env of its config (:func:`make_env`) and the observation
normalizer saved beside a model (:func:`load_normalizer`), not the trainer: the agents
(:mod:`agents.ppo_agent`) import this module, and :mod:`agents.training` does too.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.config import import_object, wrapper_specs

__all__ = [
    "RUN_FILES", "NORMALIZER_FIELDS", "make_env", "read_normalizer", "load_normalizer"
]

RUN_FILES = frozenset(
    {
        "config.yaml",
        "tb",
        "evaluations.jsonl",
        "checkpoints",
        "model.zip",
        "model.tmp.zip",
        "vecnormalize.pkl",
        "vecnormalize.pkl.tmp",
        "best_model.zip",
        "best_model.tmp.zip",
        "best_vecnormalize.pkl",
        "best_vecnormalize.pkl.tmp",
        "best_episodes.json",
        "summary.json",
        "curve.png",
    }
)
"""What :func:`agents.training.train` writes in a run folder (temporary files included)."""
NORMALIZER_FIELDS = (
    "obs_rms",
    "ret_rms",
    "clip_obs",
    "clip_reward",
    "epsilon",
    "norm_obs",
    "norm_reward",
    "gamma",
)
"""What a normalizer file holds that evaluation and resume need; older runs wrote a
``vecnormalize.pkl`` of just these as a dict instead of SB3's own ``VecNormalize.save``."""


def make_env(env_id: str, env_kwargs: Mapping | None = None, env_wrapper=None) -> gym.Env:
    """One env: ``gym.make(env_id, **env_kwargs)`` wrapped by ``env_wrapper`` in order."""
    env = gym.make(env_id, **dict(env_kwargs or {}))
    for path, kwargs in wrapper_specs(env_wrapper):
        env = import_object(path, "env_wrapper")(env, **kwargs)
    return env


def read_normalizer(path: str | os.PathLike) -> dict:
    """The statistics and settings of a saved normalizer: ``obs_rms``, ``ret_rms``,
    ``clip_obs``, ``clip_reward``, ``epsilon``, ``norm_obs``, ``norm_reward``, ``gamma``.

    Reads SB3's own ``VecNormalize.save`` (what :func:`agents.training.train` writes) and
    the plain dict of those fields that older runs wrote
    (:func:`agents.training.convert_normalizer` rewrites one).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    with open(path, "rb") as fh:
        saved = pickle.load(fh)
    if isinstance(saved, VecNormalize):
        return {key: getattr(saved, key) for key in NORMALIZER_FIELDS}
    if isinstance(saved, dict) and set(NORMALIZER_FIELDS) <= set(saved):
        return {key: saved[key] for key in NORMALIZER_FIELDS}
    raise ValueError(f"{str(path)!r} is neither a VecNormalize save nor an older run's normalizer dict")


def load_normalizer(path: str | os.PathLike) -> Callable[[np.ndarray], np.ndarray] | None:
    """The observation normalizer saved beside a model (None when the file is absent or
    does not normalize observations); either format of :func:`read_normalizer`."""
    path = Path(path)
    if not path.is_file():
        return None
    state = read_normalizer(path)
    if not state["norm_obs"]:
        return None
    rms, clip, eps = state["obs_rms"], state["clip_obs"], state["epsilon"]

    def normalize(obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - rms.mean) / np.sqrt(rms.var + eps), -clip, clip).astype(np.float32)

    return normalize
