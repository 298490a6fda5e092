"""The PPO training config: its schema, and :func:`load_config`, which checks it.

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

Each key is a field of a schema (:mod:`meso_gym.schema`) that documents it: the env-id
block is :class:`EnvBlock` (:class:`PPOArgs`, :class:`Normalize`, :class:`PolicyKwargs`
inside), the other top-level keys :class:`RunSettings` (:class:`Evaluation`,
:class:`Checkpoint`). :func:`load_config` checks every key by type and range, and what
PPO asserts across keys, and makes the env once with its wrappers, so that a bad config
fails there, naming the key (and the file), before :func:`agents.training.train` writes
anything.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym

import meso_gym  # noqa: F401  (registers the env ids)
from meso_gym.schema import ConfigError, from_mapping, read_yaml, setting, yaml_number_hint

__all__ = [
    "ACTIVATIONS", "parse_schedule", "wrapper_specs", "import_object", "PPOArgs", "Normalize",
    "PolicyKwargs", "EnvBlock", "Evaluation", "Checkpoint", "RunSettings", "SCHEMAS", "PPO_KEYS",
    "ENV_BLOCK_KEYS", "TOP_LEVEL_KEYS", "NORMALIZE_KEYS", "ppo_arguments", "policy_kwargs_from",
    "TrainConfig", "load_config"
]

ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
"""``policy_kwargs.activation_fn`` names → ``torch.nn`` classes."""


def _fail(key: str, problem: str) -> None:
    raise ConfigError(key, problem)


# ---- checks of single values -----------------------------------------------------------------
class _LinearSchedule:
    """``progress_remaining × start`` (picklable, so models save)."""

    def __init__(self, start: float):
        self.start = start

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.start


def _schedule(value):
    """A positive number, or ``"lin_<v>"`` (RL Zoo's linear schedule from ``v`` to 0) as a callable."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            raise ValueError(f"a schedule must be 'lin_<number>', got {value!r}") from None
        if not math.isfinite(start) or start <= 0:
            raise ValueError(f"a schedule must start at a positive number, got {value!r}")
        return _LinearSchedule(start)
    number = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not number or value <= 0:
        hint = yaml_number_hint(value)
        raise ValueError(f"must be a positive number or 'lin_<number>', got {value!r}{hint}")
    return float(value)


def parse_schedule(key: str, value):
    """:func:`_schedule`, a :class:`ConfigError` naming ``key`` when ``value`` is none."""
    try:
        return _schedule(value)
    except ValueError as exc:
        raise ConfigError(key, str(exc)) from None


def _policy(value: str) -> str:
    if value != "MlpPolicy":
        raise ValueError(f"only 'MlpPolicy' fits this env's Box observation, got {value!r}")
    return value


def _net_arch(value):
    layers = list(value.values()) if isinstance(value, Mapping) else [value]
    if isinstance(value, Mapping) and not (value and set(value) <= {"pi", "vf"}):
        raise ValueError(f"a mapping must have the keys 'pi' and/or 'vf', got {sorted(value)}")
    for layer in layers:
        if not isinstance(layer, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in layer
        ):
            raise ValueError(
                f"must be a list of positive layer sizes (or {{pi: [...], vf: [...]}}), got {value!r}")
    return value


def _activation(name):
    if name not in ACTIVATIONS:
        raise ValueError(f"must be one of {sorted(ACTIVATIONS)}, got {name!r}")
    import torch.nn as nn

    return getattr(nn, ACTIVATIONS[name])


def _wrapper_specs(value) -> list[tuple[str, dict]]:
    """``env_wrapper`` as ``[(import path, kwargs)]``: a string, a ``{path: kwargs}``
    mapping, or a list of either (RL Zoo's forms); None: no wrapper."""
    specs = []
    for item in [] if value is None else value if isinstance(value, list) else [value]:
        if isinstance(item, str):
            specs.append((item, {}))
            continue
        if isinstance(item, Mapping) and len(item) == 1:
            ((path, kwargs),) = item.items()
            kwargs = {} if kwargs is None else kwargs
            if isinstance(path, str) and isinstance(kwargs, Mapping):
                specs.append((path, dict(kwargs)))
                continue
        raise ValueError(f"each wrapper is 'path' or {{path: {{kwargs}}}}, got {item!r}")
    return specs


def wrapper_specs(value, key: str = "env_wrapper") -> list[tuple[str, dict]]:
    """:func:`_wrapper_specs`; a :class:`ConfigError` naming ``key`` for a malformed one."""
    try:
        return _wrapper_specs(value)
    except ValueError as exc:
        raise ConfigError(key, str(exc)) from None


def import_object(path: str, key: str = "env_wrapper"):
    """The object at import path ``package.module.Name``; a :class:`ConfigError` naming ``key``."""
    module, _, name = path.rpartition(".")
    if not module:
        _fail(key, f"{path!r} is not an import path 'package.module.Name'")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        _fail(key, f"cannot import {path!r}: {exc}")


def _init_from(value) -> str:
    """``init_from``: a non-empty path text (``{seed}`` its only placeholder)."""
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"must be a run folder's path, got {value!r}")
    try:
        value.format(seed=0)
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(f"{value!r}: only {{seed}} may be filled in ({exc!r})") from None
    return value


# ---- the schema ------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class PPOArgs:
    """PPO's keyword arguments that a config may set; the defaults are SB3's (a test keeps
    them so), and only the keys a config sets are passed to PPO."""

    learning_rate: float | Callable[[float], float] = setting(
        "Adam's step size: a positive number, or 'lin_<v>', falling linearly from v to 0 over the run.",
        3.0e-4, check=_schedule)
    n_steps: int = setting("Steps per sub-env in each rollout (a rollout is n_steps × n_envs pushes).",
                           2048, ge=1)
    batch_size: int = setting("Minibatch size of each gradient step (at most the rollout's size).", 64, ge=1)
    n_epochs: int = setting("Passes over each rollout per update.", 10, ge=1)
    gamma: float = setting("Discount factor per push.", 0.99, gt=0.0, le=1.0)
    gae_lambda: float = setting("GAE's bias/variance trade-off λ.", 0.95, ge=0.0, le=1.0)
    clip_range: float | Callable[[float], float] = setting(
        "PPO's clip of the policy ratio: a positive number or a 'lin_<v>' schedule.", 0.2, check=_schedule)
    clip_range_vf: float | Callable[[float], float] | None = setting(
        "Clip of the value function's change (in return units), or null: no clip.", None, check=_schedule)
    normalize_advantage: bool = setting("Normalize each minibatch's advantages (needs batch_size >= 2).",
                                        True)
    ent_coef: float = setting("Weight of the entropy bonus in the loss.", 0.0, ge=0.0)
    vf_coef: float = setting("Weight of the value loss in the loss.", 0.5, ge=0.0)
    max_grad_norm: float = setting("Gradients are clipped to this global norm.", 0.5, gt=0.0)
    use_sde: bool = setting("Explore with generalized state-dependent noise (gSDE; Box actions only).",
                            False)
    sde_sample_freq: int = setting("Steps between gSDE noise draws; -1: once per rollout.", -1, ge=-1)
    target_kl: float | None = setting("Stop an update's epochs early past this KL divergence; null: never.",
                                      None, gt=0.0)
    stats_window_size: int = setting("Episodes averaged in rollout/ep_rew_mean and the like.", 100, ge=1)


@dataclass(frozen=True, kw_only=True)
class Normalize:
    """``VecNormalize`` arguments (``normalize:`` as a mapping); defaults: SB3's."""

    norm_obs: bool = setting("Normalize observations by their running mean and variance.", True)
    norm_reward: bool = setting("Scale rewards by the running variance of the discounted return.", True)
    clip_obs: float = setting("Normalized observations are clipped to ± this.", 10.0, gt=0.0)
    clip_reward: float = setting("Scaled rewards are clipped to ± this.", 10.0, gt=0.0)
    gamma: float = setting("Discount of the return that scales rewards; absent: the block's gamma.", 0.99,
                           gt=0.0, le=1.0)
    epsilon: float = setting("Added to the variance before its square root, against division by 0.", 1e-8,
                             gt=0.0)


@dataclass(frozen=True, kw_only=True)
class PolicyKwargs:
    """``MlpPolicy`` arguments (``policy_kwargs:``); defaults: SB3's, passed only when set."""

    net_arch: list | dict | None = setting(
        "Hidden layer sizes, shared ([64, 64]) or per head ({pi: [...], vf: [...]}); null: SB3's [64, 64].",
        None, check=_net_arch)
    activation_fn: Any = setting(f"The hidden layers' activation by name, one of {sorted(ACTIVATIONS)} "
                                 "(SB3's default: tanh).", None, check=_activation)
    ortho_init: bool = setting("Orthogonal initialization of the weights.", True)
    log_std_init: float = setting("Initial log standard deviation of the Gaussian actions.", 0.0)
    squash_output: bool = setting("Squash actions through tanh (gSDE only: needs use_sde).", False)
    share_features_extractor: bool = setting("Actor and critic share the features extractor.", True)
    full_std: bool = setting("gSDE: one standard deviation per weight, not per action dimension.", True)


@dataclass(frozen=True, kw_only=True)
class EnvBlock(PPOArgs):
    """The env-id block: the run's env, its size, and PPO's own arguments (:class:`PPOArgs`)."""

    seed: int = setting("Training seed; sub-env i is seeded seed + i (scripts/train.py --seed overrides).",
                        0, ge=0)
    n_envs: int = setting("Sub-envs stepped together (one batched VecEnv where the wrappers allow).", 8, ge=1)
    n_timesteps: int = setting("Total pushes of the run, over all sub-envs.", ge=1)
    policy: Literal["MlpPolicy"] = setting("SB3's policy class by name.", "MlpPolicy", check=_policy)
    normalize: bool | Normalize = setting(
        "VecNormalize on the sub-envs: true/false, or a mapping of its arguments (Normalize).", False,
        what="true/false or a mapping of VecNormalize arguments")
    env_wrapper: list = setting(
        "gymnasium wrappers around each env, innermost first: 'path', {path: {kwargs}}, or a list of them.",
        factory=list, check=_wrapper_specs)
    env_kwargs: dict = setting("Keyword arguments of gym.make(env_id) (uncertainty, init, ...).",
                               factory=dict)
    policy_kwargs: PolicyKwargs = setting("MlpPolicy's arguments (PolicyKwargs).", factory=PolicyKwargs)


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """The held-out evaluation (``evaluation:``): deterministic policy, frozen normalizer."""

    episodes: int = setting("Episodes per evaluation, on the seeds seed_start + i.", 100, ge=1)
    seed_start: int = setting("The first evaluation seed, far from the training seeds and the benchmark's.",
                              900_000_000, ge=0)
    freq: int = setting("Timesteps between evaluations (one at 0 and one at the end too).", 50_000, ge=1)
    env_kwargs: dict | None = setting(
        "Keywords of the evaluation env over the training env's (e.g. train with jam: penalty, evaluate "
        "and select the best model with jam: fail); null: the training env's.", None,
        what="a mapping of env keywords")


@dataclass(frozen=True, kw_only=True)
class Checkpoint:
    """Checkpoints for ``--resume`` (``checkpoint:``)."""

    freq: int = setting("Timesteps between checkpoints of the model, its normalizer and the run's state.",
                        50_000, ge=1)


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """The top-level keys besides the env-id block."""

    evaluation: Evaluation = setting("The held-out evaluation (Evaluation).", factory=Evaluation)
    checkpoint: Checkpoint = setting("Checkpoints for --resume (Checkpoint).", factory=Checkpoint)
    torch_threads: int = setting("Torch threads of the learner (one per run: run seeds in parallel).", 1,
                                 ge=1)
    numba_threads: int = setting(
        "Numba threads of the batched push step (the sub-envs' pushes of one step). 1: serial, "
        "which trains fastest here, PPO's update running between steps on the same cores "
        "(scripts/training_speed.py measures both).", 1, ge=1)
    init_from: str | None = setting(
        "A run folder whose best model's weights and observation statistics start the run (RL Zoo's "
        "--trained-agent), {seed} replaced by the run's seed, relative to the working directory; "
        "null: from scratch.", None, check=_init_from)


SCHEMAS = (EnvBlock, PPOArgs, Normalize, PolicyKwargs, RunSettings, Evaluation, Checkpoint)
"""The training config's schemas (every field documented: a test checks)."""
PPO_KEYS = {f.name for f in dataclasses.fields(PPOArgs)}
"""PPO keyword arguments a config may set."""
ENV_BLOCK_KEYS = {f.name for f in dataclasses.fields(EnvBlock)} - PPO_KEYS
"""Keys of the env-id block besides PPO's own keyword arguments."""
TOP_LEVEL_KEYS = {f.name for f in dataclasses.fields(RunSettings)}
"""Top-level keys besides the env-id block."""
NORMALIZE_KEYS = {f.name for f in dataclasses.fields(Normalize)}
"""``VecNormalize`` arguments a config's ``normalize`` mapping may set."""


def ppo_arguments(hyperparams: Mapping, where: str = "") -> dict:
    """The PPO keyword arguments an env-id block sets, checked and converted (schedules as
    callables); ``where`` prefixes the keys in messages."""
    given = {key: value for key, value in hyperparams.items() if key in PPO_KEYS}
    args = from_mapping(PPOArgs, given, where.rstrip("."))
    return {key: getattr(args, key) for key in given}


def policy_kwargs_from(value, where: str = "") -> dict:
    """``policy_kwargs`` checked, with ``activation_fn`` given by name (``tanh``, ``relu``, ...)."""
    kwargs = from_mapping(PolicyKwargs, value, f"{where}policy_kwargs")
    return {key: getattr(kwargs, key) for key in value or {}}


# ---- the config ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainConfig:
    """A checked training config.

    :param env_id: the environment id the block is keyed by.
    :param hyperparams: the env-id block (a plain dict, as in the file; ``n_timesteps`` an int).
    :param evaluation: :class:`Evaluation` as a dict: ``episodes``, ``seed_start``, ``freq``
        and, when the config sets them, ``env_kwargs``.
    :param checkpoint: ``freq`` (timesteps).
    :param torch_threads: torch threads of the learner (one per run; run seeds in parallel).
    :param numba_threads: :attr:`RunSettings.numba_threads`.
    :param raw: the whole config as a plain dict (what :func:`agents.training.train` writes back).
    :param init_from: :attr:`RunSettings.init_from`.
    """

    env_id: str
    hyperparams: dict
    evaluation: dict
    checkpoint: dict
    torch_threads: int
    raw: dict
    init_from: str | None = None
    numba_threads: int = 1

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
        ``evaluation.env_kwargs`` over them."""
        return {**self.env_kwargs, **dict(self.evaluation.get("env_kwargs") or {})}


def load_config(source: str | os.PathLike | Mapping | TrainConfig) -> TrainConfig:
    """Read and check a training config (see the module docstring).

    :param source: a YAML path, the YAML's mapping, or a :class:`TrainConfig`.
    :raises ValueError: naming the bad key (a :class:`ConfigError`), and the file for a path.
    """
    if isinstance(source, TrainConfig):
        return source
    if isinstance(source, str | os.PathLike):
        raw = read_yaml(source, "config file")
        where = f"config file {str(source)!r}"
        try:
            return _validate(raw)
        except ConfigError as exc:
            raise ConfigError(exc.key, exc.problem, f"{where}: {exc.label}") from None
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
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
    if not isinstance(raw[env_id], Mapping):
        _fail(env_id, f"must be a mapping of hyperparameters, got {raw[env_id]!r}")
    block = raw[env_id] = dict(raw[env_id])
    env = from_mapping(EnvBlock, block, env_id)
    _check_env_block(env_id, env)
    block["n_timesteps"] = env.n_timesteps
    run = from_mapping(RunSettings, {key: raw[key] for key in TOP_LEVEL_KEYS if key in raw})
    evaluation = {key: getattr(run.evaluation, key) for key in ("episodes", "seed_start", "freq")}
    if run.evaluation.env_kwargs is not None:
        evaluation["env_kwargs"] = run.evaluation.env_kwargs
        _check_eval_env(env_id, env, run.evaluation.env_kwargs)
    return TrainConfig(env_id=env_id, hyperparams=block, evaluation=evaluation,
                       checkpoint={"freq": run.checkpoint.freq}, torch_threads=run.torch_threads, raw=raw,
                       init_from=run.init_from, numba_threads=run.numba_threads)


def _check_env_block(env_id: str, env: EnvBlock) -> None:
    """What PPO asserts across keys, or does not check at all; then the env made once
    with its wrappers (they check their own keyword arguments)."""
    where = f"{env_id}."
    rollout = env.n_steps * env.n_envs
    if rollout < 2:
        _fail(f"{where}n_steps", f"the rollout n_steps × n_envs = {rollout} must be at least 2")
    if env.batch_size > rollout:
        _fail(f"{where}batch_size", f"{env.batch_size} exceeds the rollout size n_steps × n_envs = {rollout}")
    if env.batch_size < 2 and env.normalize_advantage:
        _fail(f"{where}batch_size", "must be at least 2 with normalize_advantage (a batch's std)")
    if env.policy_kwargs.squash_output and not env.use_sde:
        _fail(f"{where}policy_kwargs.squash_output", "needs use_sde: true (SB3 squashes gSDE actions only)")
    try:
        made = gym.make(env_id, **env.env_kwargs)
    except (TypeError, ValueError) as exc:
        _fail(f"{where}env_kwargs", str(exc))
    try:
        for path, kwargs in env.env_wrapper:
            cls = import_object(path, f"{where}env_wrapper")
            if not (isinstance(cls, type) and issubclass(cls, gym.Wrapper)):
                _fail(f"{where}env_wrapper", f"{path!r} is not a gymnasium Wrapper class")
            try:
                made = cls(made, **kwargs)
            except (TypeError, ValueError) as exc:
                _fail(f"{where}env_wrapper", f"{path}: {exc}")
        if env.use_sde and not isinstance(made.action_space, gym.spaces.Box):
            _fail(f"{where}use_sde", f"gSDE needs a Box action space, the env's is {made.action_space}")
    finally:
        made.close()


def _check_eval_env(env_id: str, env: EnvBlock, env_kwargs: dict) -> None:
    """``evaluation.env_kwargs``, checked by making the evaluation env it gives."""
    try:
        gym.make(env_id, **{**env.env_kwargs, **env_kwargs}).close()
    except Exception as exc:  # noqa: BLE001  (any refusal of the env is the config's error)
        _fail("evaluation.env_kwargs", f"the evaluation env {env_id} refuses {env_kwargs!r}: {exc}")
