"""Trained PPO policies as agents that take the env's native observation and return native actions.

A run folder written by :func:`agents.training.train` holds the config it was trained
with, the model and its observation normalizer. :class:`PPOAgent` rebuilds the action
codec of the config's wrapper (``GoalFrameAction``, ``FlatBoxAction`` or
``MultiDiscreteAction``), so ``predict(obs)`` takes the env's own observation, normalizes
it as in training, runs the policy and decodes its flat action into the native ``Dict``
action, exactly like :class:`agents.planner.PlannerAgent`. The policy sees the
observation only.

Committed runs live in ``models/ppo/<train_set>/seed<k>/``; ``models/ppo/<train_set>/best.json``
names the seed with the best training-time held-out evaluation (``summary.json``'s
``best_success_rate``, then mean return). ``scripts/evaluate_ppo.py`` writes it
(``select_best``) before it tests every seed on fresh episodes.

Any other run folder loads too (:func:`load_ppo_run`, the spec ``ppo:<run folder>``), so
one's own run is benchmarked without copying it among the committed models;
:func:`model_files` lists the files a spec loads (what decides its episodes).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from pathlib import Path

import numpy as np
import yaml

from agents.observations import check_observations

__all__ = [
    "MODELS_DIR", "MODELS_DIR_V2", "MODELS_DIR_HYBRID", "PPO_MODELS", "RUN_FILES", "PPOAgent",
    "run_file_names", "committed_seeds", "committed_run", "load_ppo_agent", "load_ppo_run"
]

MODELS_DIR = Path(__file__).resolve().parent.parent / "models" / "ppo"
"""Where committed PPO runs live: ``models/ppo/<train_set>/seed<k>/``."""
MODELS_DIR_V2 = MODELS_DIR.parent / "ppo_v2"
"""Where committed PPO runs trained on PegInHole-v2 (a jam fails the episode) live:
``models/ppo_v2/<train_set>/seed<k>/`` (``configs/ppo/<set>-v2.yaml``)."""
MODELS_DIR_HYBRID = MODELS_DIR.parent / "hybrid"
"""Where committed PPO runs over the planner's primitives live
(``models/hybrid/<train_set>/seed<k>/``, ``configs/ppo/hybrid-<set>.yaml``, :mod:`agents.hybrid`)."""
PPO_MODELS = {"ppo": MODELS_DIR, "ppo-v2": MODELS_DIR_V2, "hybrid": MODELS_DIR_HYBRID}
"""PPO spec kind → the folder its committed runs live in."""
RUN_FILES = {
    "best": ("best_model.zip", "best_vecnormalize.pkl"),
    "final": ("model.zip", "vecnormalize.pkl"),
}
"""``which`` model of a run folder: its model file and the normalizer saved beside it."""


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
    :raises FileNotFoundError: no such folder, or no ``config.yaml`` or model in it.

    ``name`` (what an error about an observation names; :func:`agents.load_agent` sets it
    to the spec) defaults to the class and the folder.
    """

    def __init__(self, run_dir: str | os.PathLike, which: str = "best"):
        from stable_baselines3 import PPO

        from agents.config import load_config
        from agents.run_files import load_normalizer, make_env

        run_dir = Path(run_dir)
        model_path, norm_path = (run_dir / f for f in run_file_names(run_dir, which)[1:])
        self.run_dir = run_dir
        self.name = f"PPOAgent({str(run_dir)!r})"
        # a run trained on v1 makes its env only to check its config and read its codec: the
        # agent acts on whatever env it is given, so gymnasium's "v1 is out of date" is noise
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*is out of date\. You should consider upgrading")
            self.config = load_config(yaml.safe_load((run_dir / "config.yaml").read_text()))
            env = make_env(self.config.env_id, self.config.env_kwargs,
                           self.config.hyperparams.get("env_wrapper"))
        self.codec = _codec_of(env)
        env.close()
        if self.codec is None:
            raise ValueError(
                f"the config in {str(run_dir)!r} has no action wrapper with a codec; PPOAgent "
                "needs one to return native actions"
            )
        self.model = PPO.load(model_path, device="cpu")
        self.normalize = load_normalizer(norm_path)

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
        """One native action per observation (a list of them for a batch), and ``state``.

        :raises ValueError: an observation of the wrong shape or with non-finite entries.
        """
        rows, batched = check_observations(observation, self.name)
        rows = rows.astype(np.float32)
        if batched:
            return [self._one(o, deterministic) for o in rows], state
        return self._one(rows[0], deterministic), state


def run_file_names(run_dir: Path, which: str = "best") -> tuple[str, str, str]:
    """``(config, model, normalizer)`` file names of ``which`` model in ``run_dir``, once
    the folder, its config and its model are there."""
    if which not in RUN_FILES:
        raise ValueError(f"which must be 'best' or 'final', got {which!r}")
    model_name, norm_name = RUN_FILES[which]
    shown = str(run_dir.absolute())
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run folder {shown!r}: "
                                + ("it is a file" if run_dir.exists() else "it does not exist"))
    if not (run_dir / model_name).is_file():
        hint = (" (an unfinished run keeps its latest model in checkpoints/; continue it with "
                "scripts/train.py --resume)") if (run_dir / "checkpoints").is_dir() else ""
        raise FileNotFoundError(f"no {model_name} in {shown!r}: not a finished training run "
                                f"of scripts/train.py{hint}")
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"no config.yaml in {shown!r}: a run folder holds the config it "
                                f"was trained with beside {model_name}")
    return "config.yaml", model_name, norm_name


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


def committed_run(
    train_set: str, seed: int | None = None, models_dir: str | os.PathLike = MODELS_DIR
) -> Path:
    """The folder of the committed run trained on ``train_set``: seed ``seed``, or the best
    seed (``best.json``) when ``seed`` is None.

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
                f"{str(best)!r} is missing: scripts/evaluate_ppo.py --sets {train_set} writes it "
                "(select_best: the seed with the best training-time evaluation)"
            )
        seed = int(json.loads(best.read_text())["seed"])
    if seed not in seeds:
        raise FileNotFoundError(f"no committed PPO run {train_set!r} seed {seed}; committed seeds: {seeds}")
    return folder / f"seed{seed}"


def load_ppo_agent(
    train_set: str, seed: int | None = None, models_dir: str | os.PathLike = MODELS_DIR
) -> PPOAgent:
    """The committed PPO policy trained on ``train_set``: seed ``seed``, or the best seed
    (``best.json``) when ``seed`` is None.

    :raises FileNotFoundError: when no such model is committed.
    """
    return PPOAgent(committed_run(train_set, seed, models_dir))


def load_ppo_run(run_dir: str | os.PathLike) -> PPOAgent:
    """The best model of a run folder of ``scripts/train.py`` (as for committed runs).

    :raises FileNotFoundError: no such folder, or no ``config.yaml`` or ``best_model.zip`` in it.
    """
    return PPOAgent(Path(run_dir).expanduser())
