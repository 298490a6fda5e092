"""The sweep config: its schema, and :func:`load_sweep_config`, which checks it.

A sweep config (``configs/sweeps/<name>.yaml``) names a base training config
(``configs/ppo/<set>.yaml``, read by :func:`agents.config.load_config`) and what to vary
in its env-id block, addressed by dotted paths (``learning_rate``,
``env_kwargs.success_reward``, ``policy_kwargs.net_arch``):

.. code-block:: yaml

    base: configs/ppo/paper.yaml   # relative to the repository root (or to this file)
    study: ppo-paper               # default study name (default: the file's stem)
    n_trials: 40                   # the study's total, over all workers
    n_timesteps: 300000            # budget of each training run
    train_seeds: [0, 1]            # training runs per trial; the objective is their mean
    evaluation: {episodes: 100}    # overrides of the base's held-out evaluation block
    objective: {return_weight: 1.0e-3, return_scale: 10.0}
    sampler: {type: tpe, seed: 0, n_startup_trials: 8}      # tpe | random | grid
    pruner: {type: median, n_startup_trials: 4, n_warmup_evals: 2}  # median | percentile | none
    heartbeat: {interval_s: 60, grace_s: 180, max_retry: 3}  # RDB storages only
    output_dir: runs/sweeps        # trials write <output_dir>/<study>/trial_<n>/seed<k>/
    search_space:
      learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
      n_epochs: {type: int, low: 5, high: 20}
      policy_kwargs.net_arch: {type: categorical, choices: [[64, 64], [256, 256]]}

or, instead of ``search_space``, a grid (every combination once, Optuna's
``GridSampler``; ``sampler.type`` is then ``grid``)::

    grid:
      env_kwargs.uncertainty: [nominal, paper, 2x]
      seed: [0, 1, 2]              # a grid over the training seed replaces train_seeds

Each key is a field of a schema (:mod:`meso_gym.schema`) that documents it:
:class:`SweepFile` at the top, :class:`Objective`, :class:`Heartbeat`, the samplers'
and pruners' settings by ``type`` (:data:`SAMPLERS`, :data:`PRUNERS`) and the
distributions of ``search_space`` (:data:`DISTRIBUTIONS`). :func:`load_sweep_config`
checks every key, then what holds across keys and the base with each searched key at the
ends of its range; how a study runs on the result is :mod:`agents.tuning.sweeps`'.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.config import TrainConfig, load_config
from meso_gym.schema import ConfigError, from_mapping, read_yaml, setting

__all__ = [
    "REPO_ROOT", "DEFAULT_OUTPUT_DIR", "LABEL", "Param", "FloatSpec", "IntSpec", "CategoricalSpec",
    "DISTRIBUTIONS", "parse_param", "set_dotted", "apply_params", "SamplerSettings", "TPESettings",
    "SAMPLERS", "PrunerSettings", "MedianSettings", "PercentileSettings", "PRUNERS", "Objective",
    "Heartbeat", "SweepFile", "SCHEMAS", "SweepConfig", "load_sweep_config"
]

if TYPE_CHECKING:
    import optuna

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUTPUT_DIR = "runs/sweeps"
"""Where trials write their run folders, and the default journal file's folder."""
LABEL = "sweep config key"
"""How a sweep config's error messages introduce the bad key."""


def _fail(key: str, problem: str) -> None:
    raise ConfigError(key, problem, LABEL)


# ---- the search space ------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """One searched key: an Optuna distribution over the value at a dotted path.

    Categorical choices that Optuna cannot store (lists, mappings) are stored as their
    JSON text and decoded by :meth:`decode`.
    """

    name: str
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple = ()
    encoded: bool = False

    def suggest(self, trial: optuna.Trial) -> Any:
        """The trial's value of this key, decoded."""
        if self.kind == "float":
            return trial.suggest_float(self.name, self.low, self.high, log=self.log, step=self.step)
        if self.kind == "int":
            return trial.suggest_int(self.name, self.low, self.high, log=self.log, step=self.step or 1)
        return self.decode(trial.suggest_categorical(self.name, list(self.choices)))

    def decode(self, stored: Any) -> Any:
        """A stored parameter value as the config value."""
        return json.loads(stored) if self.encoded else stored

    def corners(self) -> list:
        """Decoded values that span the range (to validate configs on load)."""
        if self.kind == "categorical":
            return [self.decode(c) for c in self.choices]
        return [self.low, self.high]

    def to_dict(self) -> dict:
        if self.kind == "categorical":
            return {"type": self.kind, "choices": [self.decode(c) for c in self.choices]}
        out = {"type": self.kind, "low": self.low, "high": self.high, "log": self.log}
        if self.step is not None:
            out["step"] = self.step
        return out


def _store(values: Sequence, where: str) -> tuple[tuple, bool]:
    """Choices as Optuna stores them: as they are when all are None/bool/int/float/str,
    else all as JSON text."""
    plain = all(v is None or isinstance(v, bool | int | float | str) for v in values)
    stored = tuple(values) if plain else tuple(json.dumps(v) for v in values)
    if len(set(stored)) != len(stored):
        _fail(where, f"has repeated values {list(values)!r}")
    return stored, not plain


def _non_empty_list(value) -> list:
    if not isinstance(value, list) or not value:
        raise ValueError(f"must be a non-empty list, got {value!r}")
    return list(value)


@dataclass(frozen=True, kw_only=True)
class FloatSpec:
    """A ``search_space`` entry of ``type: float``: Optuna's ``suggest_float``."""

    type: str = setting("The distribution: float, int or categorical.")
    low: float = setting("The range's low end (positive on a log scale).")
    high: float = setting("The range's high end, above low.")
    log: bool = setting("Sample uniformly in log(value) rather than in the value.", False)
    step: float | None = setting("Sample on a grid of this step from low (not with log); null: no grid.",
                                 None, gt=0.0)


@dataclass(frozen=True, kw_only=True)
class IntSpec(FloatSpec):
    """A ``search_space`` entry of ``type: int``: Optuna's ``suggest_int``."""

    low: int = setting("The range's low end, included (positive on a log scale).")
    high: int = setting("The range's high end, included, above low.")
    step: int | None = setting("Sample every step-th integer from low (not with log); null: 1.", None, ge=1)


@dataclass(frozen=True, kw_only=True)
class CategoricalSpec:
    """A ``search_space`` entry of ``type: categorical``: Optuna's ``suggest_categorical``."""

    type: str = setting("The distribution: float, int or categorical.")
    choices: list = setting("The values, each once; lists and mappings are stored as their JSON text.",
                            check=_non_empty_list)


DISTRIBUTIONS = {"float": FloatSpec, "int": IntSpec, "categorical": CategoricalSpec}
"""``search_space`` entries' schemas by their ``type``."""


def _tagged(block, kinds: Mapping[str, type], key: str):
    """``block`` as the schema its ``type`` names among ``kinds``."""
    if not isinstance(block, Mapping):
        _fail(key, f"must be a mapping with a 'type' ({sorted(kinds)}), got {block!r}")
    if block.get("type") not in kinds:
        _fail(f"{key}.type", f"must be one of {sorted(kinds)}, got {block.get('type')!r}")
    return from_mapping(kinds[block["type"]], block, key)


def parse_param(name: str, spec) -> Param:
    """One ``search_space`` entry (``{type: float|int|categorical, ...}``) as a :class:`Param`."""
    where = f"search_space.{name}"
    entry = _tagged(spec, DISTRIBUTIONS, where)
    if isinstance(entry, CategoricalSpec):
        stored, encoded = _store(entry.choices, f"{where}.choices")
        return Param(name, entry.type, choices=stored, encoded=encoded)
    if not entry.low < entry.high:
        _fail(f"{where}.high", f"must exceed low ({entry.low!r}), got {entry.high!r}")
    if entry.log and entry.low <= 0:
        _fail(f"{where}.low", f"must be positive on a log scale, got {entry.low!r}")
    if entry.log and entry.step is not None:
        _fail(f"{where}.step", "cannot be combined with log: true")
    return Param(name, entry.type, low=entry.low, high=entry.high, log=entry.log, step=entry.step)


def set_dotted(block: dict, path: str, value) -> None:
    """Set ``block[a][b]... = value`` for ``path = "a.b..."``, creating mappings on the way."""
    *heads, last = path.split(".")
    node = block
    for i, head in enumerate(heads):
        child = node.get(head)
        if child is None:
            child = node[head] = {}
        elif not isinstance(child, dict):
            raise ValueError(
                f"search key {path!r}: {'.'.join(heads[: i + 1])!r} holds {child!r}, not a mapping"
            )
        node = child
    node[last] = copy.deepcopy(value)


def apply_params(base_raw: Mapping, env_id: str, values: Mapping[str, Any]) -> dict:
    """The base config (plain dict) with ``values`` set at their dotted paths in its
    env-id block."""
    raw = copy.deepcopy(dict(base_raw))
    block = raw[env_id] = dict(raw[env_id])
    for path, value in values.items():
        set_dotted(block, path, value)
    return raw


# ---- the schema ------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class SamplerSettings:
    """``sampler:`` of type ``random`` or ``grid`` (:data:`SAMPLERS`)."""

    type: str = setting("The sampler: tpe, random, or grid (with a grid block, and only then).")
    seed: int | None = setting("The sampler's seed, mixed with each worker's host:pid so that workers "
                               "draw apart; null: unseeded.", None, ge=0)


@dataclass(frozen=True, kw_only=True)
class TPESettings(SamplerSettings):
    """``sampler:`` of type ``tpe``: Optuna's ``TPESampler``."""

    n_startup_trials: int = setting("Random trials before TPE models the results.", 10, ge=0)
    multivariate: bool = setting("Model the searched keys jointly rather than one by one.", False)


SAMPLERS = {"tpe": TPESettings, "random": SamplerSettings, "grid": SamplerSettings}
"""The samplers' settings by ``type``."""


@dataclass(frozen=True, kw_only=True)
class PrunerSettings:
    """``pruner:`` of type ``none`` (:data:`PRUNERS`)."""

    type: str = setting("The pruner: median, percentile or none.")


@dataclass(frozen=True, kw_only=True)
class MedianSettings(PrunerSettings):
    """``pruner:`` of type ``median``: Optuna's ``MedianPruner``."""

    n_startup_trials: int = setting("Complete trials before any trial is pruned.", 5, ge=0)
    n_warmup_evals: int = setting("Evaluations of a trial's first training seed before it may be pruned "
                                  "(Optuna's n_warmup_steps).", 0, ge=0)


@dataclass(frozen=True, kw_only=True)
class PercentileSettings(MedianSettings):
    """``pruner:`` of type ``percentile``: Optuna's ``PercentilePruner``."""

    percentile: float = setting("A trial below this percentile of the complete trials' values at the same "
                                "step is pruned (the median pruner's is 50).", gt=0.0, lt=100.0)


PRUNERS = {"median": MedianSettings, "percentile": PercentileSettings, "none": PrunerSettings}
"""The pruners' settings by ``type``."""


@dataclass(frozen=True, kw_only=True)
class Objective:
    """``objective:``: success_rate + return_weight · tanh(mean_return / return_scale)."""

    return_weight: float = setting("Weight of the return term, a tie-break: 2 × return_weight must stay "
                                   "below one evaluation episode's worth of success rate.", 1.0e-3, ge=0.0)
    return_scale: float = setting("The mean return that tanh scales by (the env's return units).", 10.0,
                                  gt=0.0)


@dataclass(frozen=True, kw_only=True)
class Heartbeat:
    """``heartbeat:``: how an RDB storage finds and retries the trials of dead workers."""

    interval_s: int = setting("Seconds between a running trial's heartbeats.", 60, ge=1)
    grace_s: int = setting("A trial whose heartbeat is older than this (s, above interval_s) is marked "
                           "FAIL and a copy queued.", 180, ge=1)
    max_retry: int | None = setting("Retries of one trial at most; null: no limit.", 3, ge=0)


def _seeds(value) -> list[int]:
    seeds = isinstance(value, list) and all(
        isinstance(s, numbers.Integral) and not isinstance(s, bool) and s >= 0 for s in value)
    if not seeds or not value or len(set(value)) != len(value):
        raise ValueError(f"must be a non-empty list of distinct non-negative integers, got {value!r}")
    return [int(s) for s in value]


def _folder(value) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"must be a folder path, got {value!r}")
    return value


def _search_space(value) -> tuple[Param, ...]:
    if not isinstance(value, Mapping) or not value:
        raise ValueError(f"must be a non-empty mapping of dotted key: distribution, got {value!r}")
    return tuple(parse_param(str(key), spec) for key, spec in value.items())


def _grid(value) -> dict[str, list]:
    if not isinstance(value, Mapping) or not value:
        raise ValueError(f"must be a non-empty mapping of dotted key: list of values, got {value!r}")
    for key, values in value.items():
        if not isinstance(values, list) or not values:
            _fail(f"grid.{key}", f"must be a non-empty list of values, got {values!r}")
    return {str(key): list(values) for key, values in value.items()}


@dataclass(frozen=True, kw_only=True)
class SweepFile:
    """The top-level keys of a sweep config (see the module docstring)."""

    base: str = setting("The training config each trial starts from (configs/ppo/...): a path from the "
                        "working directory, the repository root or this file's folder.",
                        what="the path of a training config (configs/ppo/...)")
    study: str | None = setting("The default study name, a plain name; null: the file's stem.", None,
                                what="a plain name (no slashes or spaces)")
    n_trials: int | None = setting("The study's total of trials, over all workers; null: the grid's size "
                                   "(required without a grid).", None, ge=1)
    n_timesteps: int | None = setting("Timesteps of each training run; null: the base's n_timesteps.", None,
                                      ge=1)
    train_seeds: list[int] | None = setting(
        "The training seeds of each trial; the objective is the mean over their runs. null: the base's "
        "seed, or the searched seed.", None, check=_seeds)
    evaluation: dict = setting("Overrides of the base's evaluation block (episodes, freq, ...) for the "
                               "trials' runs.", factory=dict,
                               what="a mapping of overrides of the base's evaluation block")
    objective: Objective = setting("The objective's tie-break (Objective).", factory=Objective)
    sampler: SamplerSettings | None = setting(
        "The sampler, {type: tpe|random|grid, ...} (SAMPLERS); null: tpe, or grid with a grid block.", None,
        check=lambda value: _tagged(value, SAMPLERS, "sampler"))
    pruner: PrunerSettings | None = setting(
        "The pruner on eval/success_rate, {type: median|percentile|none, ...} (PRUNERS); null: none.", None,
        check=lambda value: _tagged(value, PRUNERS, "pruner"))
    heartbeat: Heartbeat = setting("The RDB storages' heartbeat (Heartbeat).", factory=Heartbeat)
    output_dir: str = setting("Trials write <output_dir>/<study>/trial_<n>/seed<k>/; the default journal "
                              "lies in <output_dir>/<study>/.", DEFAULT_OUTPUT_DIR, check=_folder)
    search_space: tuple[Param, ...] | None = setting(
        "Dotted key of the base's env-id block → its distribution (DISTRIBUTIONS); or a grid.", None,
        check=_search_space)
    grid: dict[str, list] | None = setting(
        "Dotted key → list of values, every combination tried once (Optuna's GridSampler); or a "
        "search_space.", None, check=_grid)


SCHEMAS = (SweepFile, Objective, Heartbeat, *dict.fromkeys(SAMPLERS.values()), *PRUNERS.values(),
           *DISTRIBUTIONS.values())
"""The sweep config's schemas (every field documented: a test checks)."""


# ---- the sweep config ------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepConfig:
    """A checked sweep config (see the module docstring).

    :param base_raw: the base training config as a plain dict, with the sweep's
        ``evaluation`` overrides merged in (what each trial trains, before its params).
    :param base_eval_raw: the base's own ``evaluation`` block (what the best config keeps).
    """

    name: str
    base: str
    env_id: str
    base_raw: dict
    base_eval_raw: dict | None
    n_trials: int
    n_timesteps: int
    train_seeds: tuple[int, ...] | None
    episodes: int
    eval_freq: int
    return_weight: float
    return_scale: float
    sampler: dict
    pruner: dict
    heartbeat: dict
    output_dir: str
    params: tuple[Param, ...] = field(default_factory=tuple)
    grid: dict | None = None

    @property
    def evals_per_run(self) -> int:
        """A bound on the evaluations of one run (at 0, every ``freq`` after, the last)."""
        return self.n_timesteps // self.eval_freq + 3

    @property
    def seeds(self) -> tuple[int, ...]:
        """The training seeds of a trial (one, sampled, when the seed itself is searched)."""
        return self.train_seeds if self.train_seeds is not None else ()

    def to_dict(self) -> dict:
        """A JSON-able record of everything that defines the study (stored with it)."""
        return {
            "name": self.name,
            "base": self.base,
            "env_id": self.env_id,
            "base_raw": self.base_raw,
            "base_eval_raw": self.base_eval_raw,
            "n_timesteps": self.n_timesteps,
            "train_seeds": list(self.train_seeds) if self.train_seeds is not None else None,
            "episodes": self.episodes,
            "eval_freq": self.eval_freq,
            "return_weight": self.return_weight,
            "return_scale": self.return_scale,
            "sampler": self.sampler,
            "pruner": self.pruner,
            "params": [{"name": p.name, **p.to_dict()} for p in self.params],
            "grid": self.grid,
        }

    def objective_value(self, success_rate: float, mean_return: float) -> float:
        """The objective of a trial from its mean success rate and mean return."""
        return float(success_rate + self.return_weight * math.tanh(mean_return / self.return_scale))


def load_sweep_config(source: str | os.PathLike | Mapping) -> SweepConfig:
    """Read and check a sweep config: a YAML path or its mapping.

    Every key is checked (:class:`SweepFile`), the base config is loaded with
    :func:`agents.config.load_config`, and the base is checked with each searched key at
    the ends of its range.

    :raises ValueError: naming the bad key (a :class:`~meso_gym.schema.ConfigError`), and
        the file for a path.
    """
    here, default_name, label = None, None, LABEL
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        raw = read_yaml(path, "sweep config")
        here, default_name = path.resolve().parent, path.stem
        label = f"sweep config file {str(path)!r}: {LABEL}"
    elif isinstance(source, Mapping):
        raw = copy.deepcopy(dict(source))
    else:
        raise ValueError(f"a sweep config is a YAML path or a mapping, got {type(source).__name__}")
    if not isinstance(raw, Mapping):
        raise ValueError(f"a sweep config must be a mapping, got {raw!r}")
    try:
        return _validate(dict(raw), here, default_name)
    except ConfigError as exc:
        raise ConfigError(exc.key, exc.problem, label) from None


def _validate(raw: dict, here: Path | None, default_name: str | None) -> SweepConfig:
    sweep = from_mapping(SweepFile, raw, root="sweep")
    base = _base(sweep.base, here)
    name = sweep.study if sweep.study is not None else default_name
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ ") or name.startswith("."):
        _fail("study", f"must be a plain name (no slashes or spaces), got {name!r}")
    base_raw, trained = _with_evaluation(base, sweep.evaluation)
    params, grid = _params(sweep)
    seed_searched = any(p.name == "seed" for p in params)
    if sweep.train_seeds is not None and seed_searched:
        _fail("train_seeds", "cannot be combined with a searched 'seed' (each trial trains the sampled seed)")
    if sweep.train_seeds is not None:
        train_seeds = tuple(sweep.train_seeds)
    else:
        train_seeds = None if seed_searched else (base.seed,)
    episodes = int(trained.evaluation["episodes"])
    _check_resolution(sweep.objective, episodes, 1 if train_seeds is None else len(train_seeds))
    sampler = dict(raw.get("sampler") or {"type": "grid" if grid is not None else "tpe"})
    if (sampler["type"] == "grid") != (grid is not None):
        _fail("sampler.type", "'grid' goes with a 'grid' block, and a 'grid' block with sampler type 'grid'")
    heartbeat = dataclasses.asdict(sweep.heartbeat)
    if heartbeat["grace_s"] <= heartbeat["interval_s"]:
        _fail("heartbeat.grace_s",
              f"must exceed interval_s ({heartbeat['interval_s']}), got {heartbeat['grace_s']}")
    _check_corners(params, base_raw, base.env_id, "grid" if grid is not None else "search_space")
    return SweepConfig(
        name=name, base=sweep.base, env_id=base.env_id, base_raw=base_raw,
        base_eval_raw=copy.deepcopy(base.raw.get("evaluation")), n_trials=_n_trials(sweep.n_trials, grid),
        n_timesteps=sweep.n_timesteps if sweep.n_timesteps is not None else base.n_timesteps,
        train_seeds=train_seeds, episodes=episodes, eval_freq=int(trained.evaluation["freq"]),
        return_weight=sweep.objective.return_weight, return_scale=sweep.objective.return_scale,
        sampler=sampler, pruner=dict(raw.get("pruner") or {"type": "none"}), heartbeat=heartbeat,
        output_dir=sweep.output_dir, params=params, grid=grid,
    )


def _resolve(path: str, relative_to: Path | None) -> Path:
    p = Path(path)
    if p.is_absolute():
        return p
    for root in (Path.cwd(), REPO_ROOT, relative_to):
        if root is not None and (root / p).is_file():
            return root / p
    return p


def _base(text: str, here: Path | None) -> TrainConfig:
    """The base training config that ``base`` names (from the working directory, the
    repository root, or ``here``, the sweep file's folder)."""
    path = _resolve(text, here)
    if not path.is_file():
        _fail("base", f"no training config at {text!r}")
    try:
        return load_config(path)
    except ValueError as exc:
        _fail("base", f"{text}: {exc}")


def _with_evaluation(base: TrainConfig, overrides: dict) -> tuple[dict, TrainConfig]:
    """The base's plain dict with the sweep's ``evaluation`` overrides, and it loaded."""
    base_raw = copy.deepcopy(base.raw)
    if not overrides:
        return base_raw, base
    base_raw["evaluation"] = {**(base_raw.get("evaluation") or {}), **overrides}
    try:
        return base_raw, load_config(base_raw)
    except ValueError as exc:
        _fail("evaluation", str(exc))


def _params(sweep: SweepFile) -> tuple[tuple[Param, ...], dict | None]:
    """The searched keys (of ``search_space`` or of ``grid``: exactly one is given), and the grid."""
    if (sweep.search_space is None) == (sweep.grid is None):
        _fail("search_space",
              "give exactly one of 'search_space' (distributions) and 'grid' (lists of values)")
    params = sweep.search_space or ()
    for key, values in (sweep.grid or {}).items():
        stored, encoded = _store(values, f"grid.{key}")
        params += (Param(key, "categorical", choices=stored, encoded=encoded),)
    for p in params:
        if not p.name or any(not part for part in p.name.split(".")):
            _fail(f"search_space.{p.name}", "is not a dotted key path")
        if p.name == "n_timesteps":
            _fail(f"search_space.{p.name}", "the budget is the sweep's n_timesteps, not a searched key")
    return params, sweep.grid


def _check_resolution(objective: Objective, episodes: int, n_runs: int) -> None:
    """The return term only breaks ties: its range stays below one evaluation episode."""
    resolution = 1.0 / (episodes * n_runs)
    if 2 * objective.return_weight >= resolution:
        _fail(
            "objective.return_weight",
            f"{objective.return_weight!r} lets the return outweigh one evaluation episode: "
            f"2 × return_weight must be below 1 / (episodes × training seeds) = "
            f"1 / ({episodes} × {n_runs}) = {resolution:.3g}",
        )


def _n_trials(n_trials: int | None, grid: dict | None) -> int:
    grid_size = math.prod(len(v) for v in grid.values()) if grid is not None else None
    if n_trials is None and grid_size is None:
        _fail("n_trials", "is required (the study's total number of trials)")
    if n_trials is None:
        return grid_size
    if grid_size is not None and n_trials > grid_size:
        _fail("n_trials", f"{n_trials} exceeds the grid's {grid_size} combinations")
    return n_trials


def _check_corners(params: tuple[Param, ...], base_raw: dict, env_id: str, key: str) -> None:
    """Every searched key at each end of its range must make a valid training config."""
    for p in params:
        for value in p.corners():
            try:
                load_config(apply_params(base_raw, env_id, {p.name: value}))
            except ValueError as exc:
                _fail(f"{key}.{p.name}", f"the value {value!r} makes an invalid training config: {exc}")
