"""PPO training from RL Zoo-shaped configs: validation, the run folder, resume, evaluation.

A config is a YAML file in the shape of RL Zoo's ``hyperparams/ppo.yml``: one block
keyed by the environment id with ``n_envs``, ``n_timesteps``, ``policy``, ``normalize``,
``env_wrapper``, ``env_kwargs``, ``policy_kwargs``, ``seed`` and PPO's own keyword
arguments, so a zoo user reads it at a glance (and ``python -m rl_zoo3.train`` can read
the block). Beside it, blocks that only our scripts read:

.. code-block:: yaml

    meso_gym/PegInHole-v1:
      seed: 0
      n_envs: 8
      n_timesteps: 1000000
      policy: MlpPolicy
      normalize: {norm_obs: true, norm_reward: false}
      env_wrapper: [{meso_gym.action_frames.GoalFrameAction: {}}]
      env_kwargs: {uncertainty: paper, init: paper}
      policy_kwargs: {net_arch: [64, 64]}
      learning_rate: 3.0e-4          # or "lin_3e-4", a linear schedule to 0
      n_steps: 256
      batch_size: 256
    evaluation: {episodes: 100, seed_start: 900000000, freq: 50000}
    checkpoint: {freq: 50000}

:func:`train` writes a run folder::

    config.yaml          the config as run (seed filled in)
    tb/                  tensorboard events: rollout/*, train/* (one per update, at its
                         step), eval/* (success_rate, ...)
    evaluations.jsonl    one line per periodic evaluation
    checkpoints/         the latest checkpoint (model, normalizer, state) for --resume
    model.zip            final model;  vecnormalize.pkl   its normalizer (VecNormalize.save)
    best_model.zip       best by eval/success_rate;  best_vecnormalize.pkl
    summary.json         final and best evaluation, timesteps, wall time
    curve.png            the learning curve, rendered from the event files

:func:`load_config` checks every key by type and range before :func:`train` writes
anything, and ``train(..., resume=True)`` continues a run from its last checkpoint, or
starts it afresh when it stopped before one.

Evaluation runs ``episodes`` single-env episodes on the fixed seeds
``seed_start + i`` with the deterministic policy and the normalizer frozen; those seeds
are far from the training seeds (``seed + i`` per sub-env) and from the benchmark's.
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import inspect
import json
import math
import os
import pickle
import shutil
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import meso_gym  # noqa: F401  (registers the env ids)
from meso_gym.task import angle_error_pi_rad

ENV_BLOCK_KEYS = {
    "seed",
    "n_envs",
    "n_timesteps",
    "policy",
    "normalize",
    "env_wrapper",
    "env_kwargs",
    "policy_kwargs",
}
"""Keys of the env-id block besides PPO's own keyword arguments."""
TOP_LEVEL_KEYS = {"evaluation", "checkpoint", "torch_threads", "init_from"}
"""Top-level keys besides the env-id block."""
EVALUATION_DEFAULTS = {"episodes": 100, "seed_start": 900_000_000, "freq": 50_000}
CHECKPOINT_DEFAULTS = {"freq": 50_000}
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


@dataclass(frozen=True)
class TrainConfig:
    """A validated training config.

    :param env_id: the environment id the block is keyed by.
    :param hyperparams: the env-id block (a plain dict, as in the file).
    :param evaluation: ``episodes``, ``seed_start``, ``freq`` (timesteps) and, optionally,
        ``env_kwargs``: keywords of the evaluation env over the training env's.
    :param checkpoint: ``freq`` (timesteps).
    :param torch_threads: torch threads of the learner (one per run; run seeds in parallel).
    :param raw: the whole config as a plain dict (what :func:`train` writes back).
    :param init_from: a run folder whose best model's weights and observation statistics
        start the run (RL Zoo's ``--trained-agent``), ``{seed}`` replaced by the run's
        seed; relative paths from the working directory; None: from scratch.
    """

    env_id: str
    hyperparams: dict
    evaluation: dict
    checkpoint: dict
    torch_threads: int
    raw: dict
    init_from: str | None = None

    @property
    def seed(self) -> int:
        return int(self.hyperparams.get("seed", 0))

    @property
    def n_envs(self) -> int:
        return int(self.hyperparams.get("n_envs", 8))

    @property
    def n_timesteps(self) -> int:
        return int(float(self.hyperparams["n_timesteps"]))

    @property
    def env_kwargs(self) -> dict:
        return dict(self.hyperparams.get("env_kwargs") or {})

    @property
    def eval_env_kwargs(self) -> dict:
        """The held-out evaluation env's keywords: the training env's, with
        ``evaluation.env_kwargs`` over them (e.g. train with ``jam: penalty``, evaluate and
        select the best model with ``jam: fail``)."""
        return {**self.env_kwargs, **dict(self.evaluation.get("env_kwargs") or {})}


# ---- checks of single values -----------------------------------------------------------------
def _fail(key: str, message: str) -> None:
    raise ValueError(f"config key {key!r}: {message}")


def _eval_env_kwargs(env_id: str, block: Mapping, value) -> dict:
    """``evaluation.env_kwargs``, checked by making the evaluation env it gives."""
    if not isinstance(value, Mapping):
        _fail("evaluation.env_kwargs", f"must be a mapping of env keywords, got {value!r}")
    merged = {**dict(block.get("env_kwargs") or {}), **dict(value)}
    try:
        gym.make(env_id, **merged).close()
    except Exception as exc:  # noqa: BLE001  (any refusal of the env is the config's error)
        _fail("evaluation.env_kwargs", f"the evaluation env {env_id} refuses {dict(value)!r}: {exc}")
    return dict(value)


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _yaml_hint(value) -> str:
    """What a string that reads as a number was meant to be: YAML 1.1 (PyYAML) reads
    ``2e3`` and ``3e-4`` as strings, and only ``2.0e3`` and ``3.0e-4`` as numbers."""
    if not isinstance(value, str):
        return ""
    try:
        number = float(value)
    except ValueError:
        return ""
    if not math.isfinite(number):
        return ""
    meant = int(number) if number.is_integer() else number
    return (
        f" (YAML reads {value} as a string: did you mean {meant}? A YAML number needs a dot"
        " and a signed exponent: 2.0e+3, 3.0e-4)"
    )


def _integer(key: str, value, low: int = 1) -> int:
    """``value`` as an integer ``>= low``; an integral float such as ``1.0e6`` counts."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        what = "a positive integer" if low == 1 else f"an integer >= {low}"
        _fail(key, f"must be {what}, got {value!r}{_yaml_hint(value)}")
    return value


def _real(key: str, value, *, gt: float | None = None, ge: float | None = None, le: float | None = None):
    """``value`` as a finite float with ``value > gt``, ``>= ge``, ``<= le`` (the bounds given)."""
    bounds = [f"{op} {bound}" for op, bound in ((">", gt), (">=", ge), ("<=", le)) if bound is not None]
    if not (
        _is_number(value)
        and (gt is None or value > gt)
        and (ge is None or value >= ge)
        and (le is None or value <= le)
    ):
        what = " and ".join(["a finite number", *bounds]).replace("number and", "number", 1)
        _fail(key, f"must be {what}, got {value!r}{_yaml_hint(value)}")
    return float(value)


def _flag(key: str, value) -> bool:
    if not isinstance(value, bool):
        _fail(key, f"must be true or false, got {value!r}")
    return value


def _optional(check: Callable):
    """``check``, or None for a YAML ``null`` (SB3's "off", e.g. ``target_kl``, ``clip_range_vf``)."""
    return lambda key, value: None if value is None else check(key, value)


def parse_schedule(key: str, value):
    """A positive number, or ``"lin_<v>"`` (RL Zoo's linear schedule from ``v`` to 0) as a callable."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            _fail(key, f"a schedule must be 'lin_<number>', got {value!r}")
        if not math.isfinite(start) or start <= 0:
            _fail(key, f"a schedule must start at a positive number, got {value!r}")
        return _LinearSchedule(start)
    if not _is_number(value) or value <= 0:
        _fail(key, f"must be a positive number or 'lin_<number>', got {value!r}{_yaml_hint(value)}")
    return float(value)


class _LinearSchedule:
    """``progress_remaining × start`` (picklable, so models save)."""

    def __init__(self, start: float):
        self.start = start

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.start


PPO_RULES: dict[str, Callable] = {
    "learning_rate": parse_schedule,
    "n_steps": _integer,
    "batch_size": _integer,
    "n_epochs": _integer,
    "gamma": lambda key, value: _real(key, value, gt=0.0, le=1.0),
    "gae_lambda": lambda key, value: _real(key, value, ge=0.0, le=1.0),
    "clip_range": parse_schedule,
    "clip_range_vf": _optional(parse_schedule),
    "normalize_advantage": _flag,
    "ent_coef": lambda key, value: _real(key, value, ge=0.0),
    "vf_coef": lambda key, value: _real(key, value, ge=0.0),
    "max_grad_norm": lambda key, value: _real(key, value, gt=0.0),
    "use_sde": _flag,
    "sde_sample_freq": lambda key, value: _integer(key, value, low=-1),
    "target_kl": _optional(lambda key, value: _real(key, value, gt=0.0)),
    "stats_window_size": _integer,
}
"""PPO's keyword arguments a config may set, each with its check ``rule(key, value) ->
value as PPO takes it`` (a schedule as a callable); ``ValueError`` naming the key."""
PPO_KEYS = set(PPO_RULES)
"""PPO keyword arguments a config may set."""
NORMALIZE_RULES: dict[str, Callable] = {
    "norm_obs": _flag,
    "norm_reward": _flag,
    "clip_obs": lambda key, value: _real(key, value, gt=0.0),
    "clip_reward": lambda key, value: _real(key, value, gt=0.0),
    "gamma": lambda key, value: _real(key, value, gt=0.0, le=1.0),
    "epsilon": lambda key, value: _real(key, value, gt=0.0),
}
"""``VecNormalize`` arguments a config's ``normalize`` mapping may set, with their checks."""
NORMALIZE_KEYS = set(NORMALIZE_RULES)


def _import_object(path: str, key: str):
    module, _, name = path.rpartition(".")
    if not module:
        _fail(key, f"{path!r} is not an import path 'package.module.Name'")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        _fail(key, f"cannot import {path!r}: {exc}")


def wrapper_specs(value, key: str = "env_wrapper") -> list[tuple[str, dict]]:
    """``env_wrapper`` as ``[(import path, kwargs)]``: a string, a ``{path: kwargs}``
    mapping, or a list of either (RL Zoo's forms)."""
    if value is None:
        return []
    items = value if isinstance(value, list) else [value]
    specs = []
    for item in items:
        if isinstance(item, str):
            specs.append((item, {}))
        elif isinstance(item, Mapping) and len(item) == 1:
            ((path, kwargs),) = item.items()
            if kwargs is None:
                kwargs = {}
            if not isinstance(path, str) or not isinstance(kwargs, Mapping):
                _fail(key, f"each wrapper is 'path' or {{path: {{kwargs}}}}, got {item!r}")
            specs.append((path, dict(kwargs)))
        else:
            _fail(key, f"each wrapper is 'path' or {{path: {{kwargs}}}}, got {item!r}")
    return specs


def _net_arch(key: str, value):
    layers = list(value.values()) if isinstance(value, Mapping) else [value]
    if isinstance(value, Mapping) and not (value and set(value) <= {"pi", "vf"}):
        _fail(key, f"a mapping must have the keys 'pi' and/or 'vf', got {sorted(value)}")
    for layer in layers:
        if not isinstance(layer, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in layer
        ):
            _fail(key, f"must be a list of positive layer sizes (or {{pi: [...], vf: [...]}}), got {value!r}")
    return value


def _activation(key: str, name):
    if name not in ACTIVATIONS:
        _fail(key, f"must be one of {sorted(ACTIVATIONS)}, got {name!r}")
    import torch.nn as nn

    return getattr(nn, ACTIVATIONS[name])


POLICY_RULES: dict[str, Callable] = {
    "net_arch": _net_arch,
    "activation_fn": _activation,
    "ortho_init": _flag,
    "log_std_init": _real,
    "squash_output": _flag,
    "share_features_extractor": _flag,
    "full_std": _flag,
}
"""``MlpPolicy`` arguments a config's ``policy_kwargs`` may set, with their checks."""


def _checked(block: Mapping, rules: Mapping[str, Callable], where: str) -> dict:
    """``block`` with each of its keys checked and converted by its rule."""
    unknown = sorted(set(block) - set(rules))
    if unknown:
        _fail(f"{where}{unknown[0]}", f"unknown key; valid keys are {sorted(rules)}")
    return {key: rules[key](f"{where}{key}", value) for key, value in block.items()}


def policy_kwargs_from(value, where: str = "") -> dict:
    """``policy_kwargs`` checked, with ``activation_fn`` given by name (``tanh``, ``relu``, ...)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        _fail(f"{where}policy_kwargs", f"must be a mapping, got {value!r}")
    return _checked(value, POLICY_RULES, f"{where}policy_kwargs.")


def read_yaml(path: str | os.PathLike, what: str):
    """The YAML document at ``path``; ``ValueError`` saying ``what`` is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{what} {str(path)!r} is not valid YAML: {exc}") from None


# ---- the config ------------------------------------------------------------------------------
def load_config(source: str | os.PathLike | Mapping | TrainConfig) -> TrainConfig:
    """Read and validate a training config (see the module docstring): every key by type
    and range, PPO's and ``VecNormalize``'s arguments included, so that a bad value fails
    here, before :func:`train` writes anything.

    :param source: a YAML path, the YAML's mapping, or a :class:`TrainConfig`.
    :raises ValueError: naming the bad key (and the file, for a path).
    """
    if isinstance(source, TrainConfig):
        return source
    if isinstance(source, str | os.PathLike):
        raw = read_yaml(source, "config file")
        try:
            return _validate(raw)
        except ValueError as exc:
            raise ValueError(f"config file {str(source)!r}: {exc}") from None
    if isinstance(source, Mapping):
        return _validate(copy.deepcopy(dict(source)))
    raise ValueError(f"a config is a YAML path or a mapping, got {type(source).__name__}")


def _validate(raw) -> TrainConfig:
    if not isinstance(raw, Mapping):
        raise ValueError(f"a config must be a mapping with one environment-id block, got {raw!r}")
    raw = dict(raw)
    env_ids = [k for k in raw if k not in TOP_LEVEL_KEYS]
    if len(env_ids) != 1:
        raise ValueError(
            f"a config needs exactly one environment-id block besides {sorted(TOP_LEVEL_KEYS)}, got {env_ids}"
        )
    env_id = env_ids[0]
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        _fail(env_id, f"not a registered environment id ({exc})")
    block = raw[env_id]
    if not isinstance(block, Mapping):
        _fail(env_id, f"must be a mapping of hyperparameters, got {block!r}")
    block = dict(block)
    _validate_env_block(env_id, block)
    raw[env_id] = block
    sections = {}
    for name, defaults in (("evaluation", EVALUATION_DEFAULTS), ("checkpoint", CHECKPOINT_DEFAULTS)):
        given = raw.get(name) or {}
        if not isinstance(given, Mapping):
            _fail(name, f"must be a mapping with keys {sorted(defaults)}, got {given!r}")
        given = dict(given)
        extra = ({"env_kwargs": given.pop("env_kwargs")}
                 if name == "evaluation" and "env_kwargs" in given else {})
        valid = sorted(defaults) + (["env_kwargs"] if name == "evaluation" else [])
        bad = sorted(set(given) - set(defaults))
        if bad:
            _fail(f"{name}.{bad[0]}", f"unknown key; valid are {valid}")
        sections[name] = {
            key: _integer(f"{name}.{key}", value, low=0 if key == "seed_start" else 1)
            for key, value in {**defaults, **given}.items()
        }
        if extra:
            sections[name]["env_kwargs"] = _eval_env_kwargs(env_id, block, extra["env_kwargs"])
    return TrainConfig(
        env_id=env_id,
        hyperparams=block,
        evaluation=sections["evaluation"],
        checkpoint=sections["checkpoint"],
        torch_threads=_integer("torch_threads", raw.get("torch_threads", 1)),
        raw=raw,
        init_from=_init_from(raw.get("init_from")),
    )


def _init_from(value) -> str | None:
    """``init_from``: None, or a non-empty path text (``{seed}`` its only placeholder)."""
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        _fail("init_from", f"must be a run folder's path, got {value!r}")
    try:
        value.format(seed=0)
    except (KeyError, IndexError, ValueError) as exc:
        _fail("init_from", f"{value!r}: only {{seed}} may be filled in ({exc!r})")
    return value


def _validate_env_block(env_id: str, block: dict) -> None:
    """Check the env-id block in place (``n_timesteps`` made an int); ``ValueError`` naming the key."""
    where = f"{env_id}."
    unknown = sorted(set(block) - ENV_BLOCK_KEYS - PPO_KEYS)
    if unknown:
        _fail(f"{where}{unknown[0]}", f"unknown key; valid keys are {sorted(ENV_BLOCK_KEYS | PPO_KEYS)}")
    if "n_timesteps" not in block:
        _fail(f"{where}n_timesteps", "is required")
    block["n_timesteps"] = _integer(f"{where}n_timesteps", block["n_timesteps"])
    n_envs = _integer(f"{where}n_envs", block.get("n_envs", 8))
    _integer(f"{where}seed", block.get("seed", 0), low=0)
    if block.get("policy", "MlpPolicy") != "MlpPolicy":
        _fail(f"{where}policy", f"only 'MlpPolicy' fits this env's Box observation, got {block['policy']!r}")
    normalize = block.get("normalize", False)
    if isinstance(normalize, Mapping):
        _checked(normalize, NORMALIZE_RULES, f"{where}normalize.")
    elif not isinstance(normalize, bool):
        _fail(
            f"{where}normalize",
            f"must be true/false or a mapping of VecNormalize arguments, got {normalize!r}",
        )
    ppo = _checked({k: v for k, v in block.items() if k in PPO_KEYS}, PPO_RULES, where)
    policy = policy_kwargs_from(block.get("policy_kwargs"), where)
    # the checks across keys that PPO makes with an assert, or not at all
    n_steps, batch = ppo.get("n_steps", 2048), ppo.get("batch_size", 64)
    if n_steps * n_envs < 2:
        _fail(f"{where}n_steps", f"the rollout n_steps × n_envs = {n_steps * n_envs} must be at least 2")
    if batch > n_steps * n_envs:
        _fail(f"{where}batch_size", f"{batch} exceeds the rollout size n_steps × n_envs = {n_steps * n_envs}")
    if batch < 2 and ppo.get("normalize_advantage", True):
        _fail(f"{where}batch_size", "must be at least 2 with normalize_advantage (a batch's std)")
    if policy.get("squash_output") and not ppo.get("use_sde", False):
        _fail(f"{where}policy_kwargs.squash_output", "needs use_sde: true (SB3 squashes gSDE actions only)")
    env_kwargs = block.get("env_kwargs") or {}
    if not isinstance(env_kwargs, Mapping):
        _fail(f"{where}env_kwargs", f"must be a mapping, got {env_kwargs!r}")
    # make the env once: the env and its wrappers check their own keyword arguments
    try:
        env = gym.make(env_id, **env_kwargs)
    except (TypeError, ValueError) as exc:
        _fail(f"{where}env_kwargs", str(exc))
    try:
        for path, kwargs in wrapper_specs(block.get("env_wrapper"), f"{where}env_wrapper"):
            cls = _import_object(path, f"{where}env_wrapper")
            if not (isinstance(cls, type) and issubclass(cls, gym.Wrapper)):
                _fail(f"{where}env_wrapper", f"{path!r} is not a gymnasium Wrapper class")
            try:
                env = cls(env, **kwargs)
            except (TypeError, ValueError) as exc:
                _fail(f"{where}env_wrapper", f"{path}: {exc}")
        if ppo.get("use_sde", False) and not isinstance(env.action_space, gym.spaces.Box):
            _fail(f"{where}use_sde", f"gSDE needs a Box action space, the env's is {env.action_space}")
    finally:
        env.close()


# ---- environments ---------------------------------------------------------------------------
def make_env(env_id: str, env_kwargs: Mapping | None = None, env_wrapper=None) -> gym.Env:
    """One env: ``gym.make(env_id, **env_kwargs)`` wrapped by ``env_wrapper`` in order."""
    env = gym.make(env_id, **dict(env_kwargs or {}))
    for path, kwargs in wrapper_specs(env_wrapper):
        env = _import_object(path, "env_wrapper")(env, **kwargs)
    return env


def batched_vec_env(env_id: str, env_kwargs: Mapping | None, env_wrapper, n_envs: int):
    """The batched :class:`~meso_gym.envs.vector.PegInHoleVecEnv` (every sub-env's push in
    one compiled call per step) that steps exactly as ``DummyVecEnv`` of ``n_envs``
    :func:`make_env` envs, or None when there is none: the env must be the peg-in-hole
    env with no time limit, wrapped by one action codec (:class:`meso_gym.wrappers.CodecAction`:
    ``FlatBoxAction``, ``MultiDiscreteAction``, ``GoalFrameAction``) and nothing else."""
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    from meso_gym.envs.peg_in_hole import PegInHoleEnv
    from meso_gym.envs.vector import PegInHoleVecEnv
    from meso_gym.wrappers import CodecAction

    spec = gym.spec(env_id)
    if spec.entry_point != "meso_gym.envs.peg_in_hole:PegInHoleEnv" or spec.max_episode_steps:
        return None
    probe = make_env(env_id, env_kwargs, env_wrapper)
    if not isinstance(probe, CodecAction):
        return None
    inner = probe.env
    while isinstance(inner, OrderEnforcing | PassiveEnvChecker):  # what gym.make adds
        inner = inner.env
    if type(inner) is not PegInHoleEnv:
        return None
    return PegInHoleVecEnv(num_envs=n_envs, action_format=probe.codec,
                           **{**spec.kwargs, **dict(env_kwargs or {})})


def make_vec_env(config: TrainConfig, seed: int):
    """``n_envs`` envs (seeded ``seed + i``): the batched VecEnv where one exists
    (:func:`batched_vec_env`: the same steps, faster), else a ``DummyVecEnv`` with
    ``VecMonitor``; ``VecNormalize`` on top when the config asks for it."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    hp = config.hyperparams

    def factory():
        return make_env(config.env_id, config.env_kwargs, hp.get("env_wrapper"))

    venv = batched_vec_env(config.env_id, config.env_kwargs, hp.get("env_wrapper"), config.n_envs)
    if venv is None:
        venv = VecMonitor(DummyVecEnv([factory] * config.n_envs), info_keywords=("is_success",))
    venv.seed(seed)
    normalize = hp.get("normalize", False)
    if normalize:
        kwargs = dict(normalize) if isinstance(normalize, Mapping) else {}
        kwargs.setdefault("gamma", hp.get("gamma", 0.99))
        venv = VecNormalize(venv, **kwargs)
    return venv


# ---- evaluation ------------------------------------------------------------------------------
def evaluate_policy_episodes(predict: Callable[[np.ndarray], np.ndarray], env: gym.Env, seeds) -> dict:
    """Run one episode per seed with ``predict(obs) -> action``; success, return, length,
    jams, field-of-view exits and final errors (µm, degrees)."""
    rows = []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        ret, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(predict(obs))
            ret += float(reward)
            length += 1
            done = terminated or truncated
        pose = info["true_pose"]
        rows.append(
            {
                "seed": int(seed),
                "success": bool(info["is_success"]),
                "return": ret,
                "pushes": length,
                "jams": int(info["jams"]),
                "fov_exit": not info["in_view"],
                "position_error_um": float(math.hypot(pose[0], pose[1])),
                "angle_error_deg": math.degrees(angle_error_pi_rad(float(pose[2]))),
            }
        )
    n = len(rows)
    return {
        "episodes": n,
        "success_rate": sum(r["success"] for r in rows) / n,
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "mean_length": float(np.mean([r["pushes"] for r in rows])),
        "jams_per_episode": float(np.mean([r["jams"] for r in rows])),
        "fov_exit_rate": sum(r["fov_exit"] for r in rows) / n,
        "median_position_error_um": float(np.median([r["position_error_um"] for r in rows])),
        "median_angle_error_deg": float(np.median([r["angle_error_deg"] for r in rows])),
        "rows": rows,
    }


def _policy_predict(model, obs_normalizer):
    def predict(obs):
        o = obs_normalizer(np.asarray(obs)[None]) if obs_normalizer is not None else np.asarray(obs)[None]
        action, _ = model.predict(o, deterministic=True)
        return action[0]

    return predict


# ---- the run ---------------------------------------------------------------------------------
def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _save_model(model, venv, model_path: Path, norm_path: Path) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    with signals_deferred():  # a Ctrl-C or SIGTERM lands after the pair is written
        tmp = model_path.with_name(model_path.stem + ".tmp.zip")
        model.save(tmp)
        os.replace(tmp, model_path)
        if isinstance(venv, VecNormalize):
            tmp = norm_path.with_name(norm_path.name + ".tmp")
            venv.save(tmp)
            os.replace(tmp, norm_path)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT and SIGTERM back while a checkpoint's files (or a sweep's record in its
    storage) are written, so that an interrupt never leaves a model beside the state of an
    older one, or a storage lock held: a signal that arrives meanwhile is handled, by the
    handler it would have met, once the block is done.

    (Blocking them with ``pthread_sigmask`` would not do: the kernel hands a process's
    signal to any thread not blocking it, such as TensorBoard's writer.)"""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set handlers, and only it runs them
        return
    caught: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, frame: caught.append(signum)) for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in caught[:1]:
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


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


def read_normalizer(path: str | os.PathLike) -> dict:
    """The statistics and settings of a saved normalizer: ``obs_rms``, ``ret_rms``,
    ``clip_obs``, ``clip_reward``, ``epsilon``, ``norm_obs``, ``norm_reward``, ``gamma``.

    Reads SB3's own ``VecNormalize.save`` (what :func:`train` writes) and the plain dict
    of those fields that older runs wrote (:func:`convert_normalizer` rewrites one).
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


def convert_normalizer(path: str | os.PathLike, config) -> bool:
    """Rewrite an older run's normalizer dict at ``path`` as SB3's own ``VecNormalize``
    save (loadable by ``VecNormalize.load(path, venv)``), the statistics unchanged bit for
    bit; ``config`` is the run's (its ``config.yaml``), which gives the observation space.

    :returns: whether the file was rewritten (False: it already was a ``VecNormalize`` save).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    with open(path, "rb") as fh:
        if isinstance(pickle.load(fh), VecNormalize):
            return False
    state = read_normalizer(path)
    cfg = load_config(config)
    venv = make_vec_env(cfg, cfg.seed)
    if not isinstance(venv, VecNormalize):
        raise ValueError(f"{str(path)!r}: its run's config does not normalize (no 'normalize' key)")
    for key, value in state.items():
        setattr(venv, key, copy.deepcopy(value))
    tmp = path.with_name(path.name + ".tmp")
    venv.save(tmp)
    os.replace(tmp, path)
    venv.close()
    return True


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


class _RunCallback(BaseCallback):
    """Hooks :class:`_Run` into SB3's training loop."""

    def __init__(self, run: _Run):
        super().__init__()
        self.run = run

    def _on_training_start(self) -> None:
        self.run.on_start(self.model)

    def _on_rollout_start(self) -> None:
        self.run.on_update_done(self.model)

    def _on_training_end(self) -> None:
        self.logger.dump(self.model.num_timesteps)  # the last update's train/*

    def _on_step(self) -> bool:
        self.run.on_step(self.locals)
        return True

    def _on_rollout_end(self) -> None:
        self.run.on_rollout_end(self.logger)


class _Run:
    def __init__(self, config: TrainConfig, out: Path, total: int, on_eval, progress: bool, state: dict):
        self.config, self.out, self.total = config, out, total
        self.on_eval, self.progress = on_eval, progress
        self.state = state  # next_eval, next_checkpoint, best_success_rate, best_return, evaluations
        self.eval_env = make_env(config.env_id, config.eval_env_kwargs, config.hyperparams.get("env_wrapper"))
        ev = config.evaluation
        self.eval_seeds = [ev["seed_start"] + i for i in range(ev["episodes"])]
        self.bar = None
        self.jams = self.pushes = self.exits = self.episodes = 0

    def on_start(self, model) -> None:
        if self.progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total, initial=model.num_timesteps, unit="step", desc="PPO", dynamic_ncols=True
            )

    def on_step(self, loc: Mapping) -> None:
        infos = loc["infos"]
        for info, done in zip(infos, loc["dones"], strict=True):
            self.pushes += 1
            self.jams += int(bool(info.get("jammed", False)))
            if done:
                self.episodes += 1
                self.exits += int(not info.get("in_view", True))
        if self.bar is not None:
            self.bar.update(len(infos))

    def on_rollout_end(self, logger) -> None:
        if self.pushes:
            logger.record("rollout/jam_rate", self.jams / self.pushes)
        if self.episodes:
            logger.record("rollout/fov_exit_rate", self.exits / self.episodes)
        self.jams = self.pushes = self.exits = self.episodes = 0

    def on_update_done(self, model) -> None:
        """After each update (at the next rollout's start): write its ``train/*`` at this
        step, evaluate and checkpoint when due.

        SB3 records ``train/*`` after its per-rollout dump, so without this dump they would
        wait for the next rollout's (one update late) or an evaluation's (two updates at once).
        """
        t = model.num_timesteps
        metrics = None
        if t >= self.state["next_eval"]:
            metrics = self.evaluate(model, notify=False)  # dumps train/* with eval/*
            self.state["next_eval"] = t + self.config.evaluation["freq"]
        else:
            model.logger.dump(t)
        if t >= self.state["next_checkpoint"]:
            self.state["next_checkpoint"] = t + self.config.checkpoint["freq"]
            self.checkpoint(model)
        self._report()
        if metrics is not None:  # after the checkpoint, so a stop here loses nothing
            self.notify(t, metrics)

    def notify(self, t: int, metrics: dict) -> None:
        if self.on_eval is not None:
            self.on_eval(
                t,
                {
                    "success_rate": metrics["success_rate"],
                    "mean_return": metrics["mean_return"],
                    "mean_length": metrics["mean_length"],
                },
            )

    def evaluate(self, model, notify: bool = True) -> dict:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = model.get_env()
        normalizer = None
        if isinstance(venv, VecNormalize) and venv.norm_obs:
            normalizer = venv.normalize_obs
        metrics = evaluate_policy_episodes(_policy_predict(model, normalizer), self.eval_env, self.eval_seeds)
        rows = metrics.pop("rows")
        t = int(model.num_timesteps)
        for key, value in metrics.items():
            model.logger.record(f"eval/{key}", value)
        model.logger.dump(t)
        entry = {"timesteps": t, "wall_s": self.state["wall_s"] + time.time() - self.state["t0"], **metrics}
        self.state["evaluations"].append(entry)
        with open(self.out / "evaluations.jsonl", "a") as fh:
            fh.write(json.dumps(entry) + "\n")
        key = (metrics["success_rate"], metrics["mean_return"])
        if key > (self.state["best_success_rate"], self.state["best_return"]):
            self.state["best_success_rate"], self.state["best_return"] = key
            self.state["best_timesteps"] = t
            _save_model(model, venv, self.out / "best_model.zip", self.out / "best_vecnormalize.pkl")
            (self.out / "best_episodes.json").write_text(json.dumps(rows))
        if notify:
            self.notify(t, metrics)
        return metrics

    def checkpoint(self, model) -> None:
        ck = self.out / "checkpoints"
        ck.mkdir(exist_ok=True)
        state = {
            **self.state,
            "num_timesteps": int(model.num_timesteps),
            "wall_s": self.state["wall_s"] + time.time() - self.state["t0"],
        }
        state.pop("t0")
        with signals_deferred():  # the model, its normalizer and the state of one moment
            _save_model(model, model.get_env(), ck / "model.zip", ck / "vecnormalize.pkl")
            _atomic_write(ck / "state.json", json.dumps(state).encode())

    def _report(self) -> None:
        if self.bar is not None and self.state["evaluations"]:
            last = self.state["evaluations"][-1]
            self.bar.set_postfix(
                success=f"{last['success_rate']:.2f}", best=f"{self.state['best_success_rate']:.2f}"
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.eval_env.close()


def ppo_kwargs(config: TrainConfig) -> dict:
    """PPO's keyword arguments from a config: its PPO keys, schedules parsed, the policy's
    arguments resolved (:func:`policy_kwargs_from`)."""
    hp = config.hyperparams
    kwargs = _checked({k: v for k, v in hp.items() if k in PPO_KEYS}, PPO_RULES, "")
    kwargs["policy_kwargs"] = policy_kwargs_from(hp.get("policy_kwargs"))
    return kwargs


def _start_from(model, venv, run_dir: Path) -> None:
    """Load ``run_dir``'s best model weights into ``model`` and its observation (and return)
    statistics into ``venv`` when it normalizes: the start of a fine-tuning run."""
    from stable_baselines3.common.vec_env import VecNormalize

    model_path, norm_path = run_dir / "best_model.zip", run_dir / "best_vecnormalize.pkl"
    if not model_path.is_file():
        raise FileNotFoundError(f"init_from: no {model_path.name} in {str(run_dir)!r}")
    try:
        model.set_parameters(str(model_path), exact_match=True, device="cpu")
    except Exception as exc:  # noqa: BLE001  (shapes or keys that do not match: the config's error)
        raise ValueError(f"init_from: {str(model_path)!r} does not fit this config's policy: {exc}") from exc
    if isinstance(venv, VecNormalize):
        if not norm_path.is_file():
            raise FileNotFoundError(f"init_from: no {norm_path.name} in {str(run_dir)!r}, and this "
                                    "config normalizes observations")
        saved = read_normalizer(norm_path)
        if saved["obs_rms"].mean.shape != venv.obs_rms.mean.shape:
            raise ValueError(f"init_from: {str(norm_path)!r} normalizes observations of shape "
                             f"{saved['obs_rms'].mean.shape}, this env's are {venv.obs_rms.mean.shape}")
        venv.obs_rms, venv.ret_rms = saved["obs_rms"], saved["ret_rms"]


def train(
    config,
    *,
    out_dir: str | os.PathLike,
    seed: int | None = None,
    resume: bool = False,
    n_timesteps: int | None = None,
    on_eval: Callable[[int, dict], None] | None = None,
    progress: bool = True,
) -> dict:
    """Train PPO from a config into ``out_dir`` (see the module docstring).

    :param config: a YAML path, mapping or :class:`TrainConfig`.
    :param out_dir: the run folder (created; must be empty unless ``resume``).
    :param seed: the training seed (default: the config's ``seed``).
    :param resume: continue the run in ``out_dir`` as it was started (its ``config.yaml``)
        to the same total steps: from ``checkpoints/``, or afresh when it stopped before
        its first checkpoint (its files are cleared; a folder holding anything else is refused).
    :param n_timesteps: override the config's ``n_timesteps`` (sweeps' budgets).
    :param on_eval: called as ``on_eval(timesteps, metrics)`` after each evaluation; an
        exception it raises stops training and propagates.
    :param progress: show a tqdm bar.
    :returns: the summary written to ``summary.json``.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    cfg = load_config(config)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        cfg.hyperparams["seed"] = seed
    if n_timesteps is not None:
        if isinstance(n_timesteps, bool) or not isinstance(n_timesteps, int) or n_timesteps < 1:
            raise ValueError(f"n_timesteps must be a positive integer, got {n_timesteps!r}")
        cfg.hyperparams["n_timesteps"] = n_timesteps
    out = Path(out_dir)
    ck = out / "checkpoints"
    from_checkpoint = resume and (ck / "state.json").is_file()
    if resume and (out / "config.yaml").is_file():
        # the run as it was started (its config and seed), to the same total unless overridden
        saved = load_config(out / "config.yaml")
        if n_timesteps is not None:
            saved.hyperparams["n_timesteps"] = n_timesteps
        cfg = saved
    stale = [] if from_checkpoint else _unstarted_run_files(out, resume)
    seed = cfg.seed
    torch.set_num_threads(cfg.torch_threads)

    venv = make_vec_env(cfg, seed)
    if from_checkpoint:
        state = json.loads((ck / "state.json").read_text())
        model = PPO.load(ck / "model.zip", env=venv, device="cpu")
        if (ck / "vecnormalize.pkl").is_file():
            saved_norm = read_normalizer(ck / "vecnormalize.pkl")
            venv.obs_rms, venv.ret_rms = saved_norm["obs_rms"], saved_norm["ret_rms"]
        # new episodes after the restart: seed the sub-envs apart from the first run's
        venv.seed(seed + 1_000_003 * (1 + state["num_timesteps"]))
        model.set_random_seed(seed + state["num_timesteps"])
    else:
        state = {
            "next_eval": 0,
            "next_checkpoint": cfg.checkpoint["freq"],
            "best_success_rate": -1.0,
            "best_return": -math.inf,
            "best_timesteps": 0,
            "evaluations": [],
            "wall_s": 0.0,
            "num_timesteps": 0,
        }
        model = PPO(
            cfg.hyperparams.get("policy", "MlpPolicy"),
            venv,
            seed=seed,
            device="cpu",
            verbose=0,
            **ppo_kwargs(cfg),
        )
        if cfg.init_from is not None:
            _start_from(model, venv, Path(cfg.init_from.format(seed=seed)))
    # the folder is written only once the model stands, so a config PPO refuses leaves none
    for path in stale:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg.raw, sort_keys=False))
    total = cfg.n_timesteps
    state["t0"] = time.time()
    model.set_logger(configure(str(out / "tb"), ["tensorboard"]))
    run = _Run(cfg, out, total, on_eval, progress, state)
    try:
        remaining = total - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=_RunCallback(run),
                reset_num_timesteps=False,
                progress_bar=False,
            )
        if not state["evaluations"] or state["evaluations"][-1]["timesteps"] != model.num_timesteps:
            run.evaluate(model)
        run.checkpoint(model)
    finally:
        run.close()
    _save_model(model, venv, out / "model.zip", out / "vecnormalize.pkl")
    venv.close()
    final = state["evaluations"][-1]
    summary = {
        "config": cfg.raw,
        "seed": seed,
        "timesteps": int(model.num_timesteps),
        "n_timesteps": total,
        "wall_s": state["wall_s"] + time.time() - state["t0"],
        "success_rate": final["success_rate"],
        "mean_return": final["mean_return"],
        "final": final,
        "best_success_rate": state["best_success_rate"],
        "best_mean_return": state["best_return"],
        "best_timesteps": state["best_timesteps"],
        "evaluation": cfg.evaluation,
        "out_dir": str(out),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_learning_curve(out)
    return summary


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
"""What :func:`train` writes in a run folder."""


def _unstarted_run_files(out: Path, resume: bool) -> list[Path]:
    """The files of a run folder that has no checkpoint, to clear before the run starts
    (afresh) in it: none for a missing or empty folder; ``FileExistsError`` for a folder
    holding files without ``resume``, or files a run does not write."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"run folder {str(out)!r} is a file")
    present = sorted(out.iterdir()) if out.exists() else []
    if present and not resume:
        raise FileExistsError(
            f"run folder {str(out)!r} is not empty; pass resume=True (--resume) to "
            "continue it, or choose another folder"
        )
    foreign = [p.name for p in present if p.name not in RUN_FILES]
    if foreign:
        raise FileExistsError(
            f"run folder {str(out)!r} has no checkpoint to resume from (checkpoints/state.json), "
            f"and it holds {foreign}, which a training run does not write; choose another folder"
        )
    return present


# ---- the learning curve from the event files -------------------------------------------------
def read_scalars(tb_dir: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the tensorboard event files under ``tb_dir``: ``{tag: [(step, value)]}``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars: dict[str, dict[int, float]] = {}
    for events in sorted(Path(tb_dir).rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            for ev in acc.Scalars(tag):
                scalars.setdefault(tag, {})[int(ev.step)] = float(ev.value)
    return {tag: sorted(values.items()) for tag, values in scalars.items()}


def plot_learning_curve(run_dir: str | os.PathLike) -> Path:
    """``curve.png``: eval success rate, episode return (train and eval) and length against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    s = read_scalars(run_dir / "tb")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = [
        (
            "success rate",
            [("eval/success_rate", "eval (held-out seeds)"), ("rollout/success_rate", "training episodes")],
        ),
        ("episode return", [("eval/mean_return", "eval"), ("rollout/ep_rew_mean", "training")]),
        ("pushes per episode", [("eval/mean_length", "eval"), ("rollout/ep_len_mean", "training")]),
    ]
    for ax, (title, series) in zip(axes, panels, strict=True):
        for tag, label in series:
            if tag in s:
                steps, values = zip(*s[tag], strict=True)
                ax.plot(
                    steps, values, label=label, marker="o" if tag.startswith("eval") else None, markersize=3
                )
        ax.set_title(title)
        ax.set_xlabel("timesteps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylim(-0.03, 1.03)
    fig.suptitle(f"{run_dir}", fontsize=9)
    fig.tight_layout()
    path = run_dir / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ppo_signature_keys() -> set[str]:
    """PPO's constructor keywords (used by the tests to check :data:`PPO_KEYS`)."""
    from stable_baselines3 import PPO

    return set(inspect.signature(PPO.__init__).parameters)
