"""Robustness sweeps: success against one uncertainty parameter, inside and outside the set.

A **sweep cell** is one agent (an :func:`agents.load_agent` spec, unchanged: built or
trained for its own set) on episodes whose uncertainty is the ``paper`` set (:data:`BASE_SET`)
except for one **axis** (:data:`AXES`) held at ``value``:

==============  ==================================================================================
axis            what ``value`` is
==============  ==================================================================================
``mu``          the episode's true μ, pinned (``reset(options={"params": ...})``)
``beta_deg``    the true DTP misalignment β (degrees), pinned; the commands still use the nominal β
``e_ratio``     the true ``e_θ/e_x`` as a multiple of the nominal ratio (``e_x`` pinned at its
                nominal value, ``e_θ`` at ``value`` × its own); only the ratio moves the part
``sensing``     the sensing bound (x, y and θ) as a multiple of the paper's (±5 µm, ±0.3°)
``placement``   the probe placement bound as a multiple of the paper's (±5 µm)
``scale``       every bound of the paper set × ``value`` (:meth:`UncertaintySet.scaled`)
==============  ==================================================================================

Everything not on the axis is drawn as in the ``paper`` set, from the same generator
calls: episode ``i`` of every cell runs on seed ``seed_start + i``, so the sensing,
placement and start draws are common to every value and every agent (a pinned
parameter's own draw is made and replaced). ``scale = 1`` is the ``paper`` set itself:
its cells are the benchmark's ``paper`` cells.

``in_range`` (:func:`in_range`) says whether ``value`` lies in the agent's design set
(:func:`design_range`: its training set for PPO, the set a planner is built for).

The machinery is the benchmark's (:mod:`agents.evaluation`): :func:`~agents.evaluation.episodes.run_episode`
plays each episode, :class:`~agents.evaluation.runner.Cell` names and stores cells (one CSV per
cell under ``DIR/cells/``; a rerun skips stored cells), agents are loaded and warmed up
by :func:`~agents.evaluation.runner.prepare`, worker processes start with the benchmark's
initializer, and a :class:`~agents.evaluation.episodes.HarnessError` stops the run. Only the env
of a cell is built here (:func:`make_sweep_env`), as the benchmark's ``make_env`` knows
named test sets only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.evaluation.episodes import ENV_IDS, PYMUNK_SUFFIX, check_inits
from agents.evaluation.runner import Cell, agent_fingerprint, run_cells, write_rows
from agents.evaluation.statistics import _agent_order, spread, summarize
from agents.registry import PPO_KINDS, parse_spec
from meso_gym.envs import ENV_ID_V2
from meso_gym.uncertainty import PARAM_FIELDS, UncertaintySet, load_uncertainty_set

__all__ = [
    "BASE_SET", "ENGINES", "Axis", "AXES", "check_axis", "sweep_uncertainty", "PinParams",
    "make_sweep_env", "design_set", "design_range", "in_range", "value_label", "SweepCell",
    "sweep_fingerprint", "make_sweep_cells", "run_sweep", "SUMMARY_KEYS", "summarize_cell",
    "ppo_seed_medians", "design_ranges", "agent_order", "report_lines", "write_outputs"
]

BASE_SET = "paper"
"""The set every axis departs from: what is not on the axis is drawn as in it."""
ENGINES = ("quasi-static", "pymunk")
"""The push engines a sweep runs on (the env's ``backend``)."""
_TOL = 1e-9
"""Relative slack of :func:`in_range` at a range's ends (the set files' decimals)."""


@dataclass(frozen=True)
class Axis:
    """One parameter of the sweep."""

    name: str
    label: str
    """The x label of its plot."""
    values: tuple[float, ...]
    """The default grid, inside and outside the ``paper`` set."""
    description: str


AXES = {a.name: a for a in (
    Axis("mu", "true μ (probe–part friction)", (0.20, 0.25, 0.30, 0.33, 0.36, 0.40, 0.45, 0.50, 0.55),
         "the episode's true μ, pinned"),
    Axis("beta_deg", "true β, DTP misalignment (°)", (-1.0, -0.5, 0.0, 0.2, 0.4, 0.8, 1.2, 2.0),
         "the episode's true β in degrees, pinned (the probe commands still assume the nominal 0.2°)"),
    Axis("e_ratio", "true e_θ/e_x (× nominal)", (0.6, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5),
         "the true damping ratio e_θ/e_x as a multiple of the nominal one (e_x nominal, e_θ scaled)"),
    Axis("sensing", "sensing bound (× paper: ±5 µm, ±0.3°)", (0.0, 1.0, 2.0, 3.0, 4.0, 6.0),
         "the sensing bound in x, y and θ as a multiple of the paper set's"),
    Axis("placement", "probe placement bound (× paper: ±5 µm)", (0.0, 1.0, 2.0, 3.0, 4.0, 6.0),
         "the probes' placement bound as a multiple of the paper set's (the stopping latency stays)"),
    Axis("scale", "every bound scaled (× paper set)", (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0),
         "every bound of the paper set (parameters, sensing, placement, stopping) scaled together"),
)}
"""The sweep's axes, by name, in report order."""


def check_axis(name: str) -> Axis:
    """The axis called ``name``, else a ``ValueError`` listing the valid ones."""
    if name not in AXES:
        raise ValueError(f"unknown parameter {name!r}; valid are {', '.join(AXES)}")
    return AXES[name]


# ---- the test set of a value -------------------------------------------------------------------
def _check_value(parameter: str, value: float) -> float:
    check_axis(parameter)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{parameter}: a value must be a finite number, got {value!r}")
    if parameter in ("mu", "e_ratio", "sensing", "placement", "scale") and value < 0:
        raise ValueError(f"{parameter}: a value must be >= 0, got {value}")
    if parameter == "e_ratio" and value == 0:
        raise ValueError("e_ratio: a value must be > 0 (e_θ > 0)")
    return float(value)


def sweep_uncertainty(parameter: str, value: float, base: str | UncertaintySet = BASE_SET,
                      ) -> tuple[UncertaintySet, dict[str, float]]:
    """``(set, pinned)`` of one axis value: the env's uncertainty set and the parameters
    that each ``reset`` pins (names and units of ``info["params"]``: β as ``beta_deg``).

    :raises ValueError: an unknown axis, or a value that is not a valid parameter or bound.
    """
    value = _check_value(parameter, value)
    base = load_uncertainty_set(base)
    nominal = base.nominal
    if parameter == "mu":
        nominal.replace(mu=value)  # validates
        return base, {"mu": value}
    if parameter == "beta_deg":
        return base, {"beta_deg": value}
    if parameter == "e_ratio":
        return base, {"e_x": nominal.e_x, "e_theta": value * nominal.e_theta}
    if parameter == "sensing":
        return dataclasses.replace(base, name=f"{base.name}-sensing{value:g}",
                                   sensing_position_um=value * base.sensing_position_um,
                                   sensing_angle_rad=value * base.sensing_angle_rad), {}
    if parameter == "placement":
        return dataclasses.replace(base, name=f"{base.name}-placement{value:g}",
                                   actuation_um=value * base.actuation_um), {}
    return (base if value == 1.0 else base.scaled(value)), {}


class PinParams(gym.Wrapper):
    """Every ``reset`` sets the given true parameters (``reset(options={"params": ...})``,
    names and units of ``info["params"]``), the env's own draws still made; the env's
    warning that they lie outside its set is silenced (they are meant to)."""

    def __init__(self, env: gym.Env, params: Mapping[str, float]):
        super().__init__(env)
        self.params = dict(params)

    def reset(self, *, seed=None, options=None):
        options = dict(options or {})
        options["params"] = {**self.params, **dict(options.get("params") or {})}
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="reset params outside", category=UserWarning)
            return self.env.reset(seed=seed, options=options)


def make_sweep_env(parameter: str, value: float, init: str = "paper", env_id: str = ENV_ID_V2,
                   engine: str = "quasi-static") -> gym.Env:
    """The env of one axis value (as :func:`agents.evaluation.episodes.make_env` builds a test set's:
    no trajectories recorded), wrapped in :class:`PinParams` where the axis pins a parameter."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid are {', '.join(ENGINES)}")
    uset, pinned = sweep_uncertainty(parameter, value)
    env = gym.make(env_id, uncertainty=uset, init=init, record_trajectory=False, backend=engine)
    return PinParams(env, pinned) if pinned else env


# ---- in or out of an agent's set ---------------------------------------------------------------
def design_set(spec: str) -> str | None:
    """The set an agent was trained or built for (None: unknown, or ``random``)."""
    kind, uset, _ = parse_spec(spec)
    if kind == "nominal-planner":
        return "nominal"
    if kind in ("paper-plan", "paper-plan-corrected-dv"):
        return "paper"
    return None if kind == "random" else uset


def _interval(uset: UncertaintySet, name: str) -> tuple[float, float]:
    nominal = getattr(uset.nominal, name)
    return uset.param_bounds.get(name, (nominal, nominal))


def _ratio(allowed: float, half: float) -> float:
    return math.inf if half == 0 else allowed / half


def _max_scale(uset: UncertaintySet, base: UncertaintySet) -> float | None:
    """The largest ``f`` with ``base.scaled(f)`` inside ``uset`` (None: not even ``f = 0``,
    the base's nominal model, is inside)."""
    limits = [_ratio(getattr(uset, a), getattr(base, a)) for a in
              ("sensing_position_um", "sensing_angle_rad", "actuation_um", "stop_latency_s")]
    for name in PARAM_FIELDS:
        centre = getattr(base.nominal, name)
        (b_lo, b_hi), (s_lo, s_hi) = _interval(base, name), _interval(uset, name)
        slack = _TOL * max(1.0, abs(centre))
        if not s_lo - slack <= centre <= s_hi + slack:
            return None
        limits += [_ratio(max(centre - s_lo, 0.0), centre - b_lo),
                   _ratio(max(s_hi - centre, 0.0), b_hi - centre)]
    return min(limits)


def design_range(uset: str | UncertaintySet, parameter: str,
                 base: str | UncertaintySet = BASE_SET) -> tuple[float, float] | None:
    """The values of ``parameter`` (in the axis's units) that lie in ``uset``: a
    parameter's bounds (its nominal value where the set does not vary it), the ratios
    ``e_θ/e_x`` of the set's box over the nominal ratio, or ``[0, f]`` for a bound (the
    largest multiple of the base's that the set allows). None: no value does."""
    check_axis(parameter)
    uset, base = load_uncertainty_set(uset), load_uncertainty_set(base)
    if parameter == "mu":
        return _interval(uset, "mu")
    if parameter == "beta_deg":
        return tuple(math.degrees(v) for v in _interval(uset, "beta"))
    if parameter == "e_ratio":
        (x_lo, x_hi), (t_lo, t_hi) = _interval(uset, "e_x"), _interval(uset, "e_theta")
        r0 = base.nominal.e_theta / base.nominal.e_x
        return (t_lo / x_hi / r0, t_hi / x_lo / r0)
    if parameter == "sensing":
        return (0.0, min(_ratio(uset.sensing_position_um, base.sensing_position_um),
                         _ratio(uset.sensing_angle_rad, base.sensing_angle_rad)))
    if parameter == "placement":
        return (0.0, _ratio(uset.actuation_um, base.actuation_um))
    top = _max_scale(uset, base)
    return None if top is None else (0.0, top)


def in_range(spec: str, parameter: str, value: float) -> bool | None:
    """Whether ``value`` lies in the design set of agent ``spec`` (:func:`design_range`,
    ends included); None for an agent without a known set."""
    name = design_set(spec)
    if name is None:
        return None
    span = design_range(name, parameter)
    if span is None:
        return False
    slack = _TOL * max(1.0, abs(value))
    return bool(span[0] - slack <= value <= span[1] + slack)


# ---- cells --------------------------------------------------------------------------------------
def value_label(parameter: str, value: float, engine: str = "quasi-static") -> str:
    """A cell's ``test_set`` name: ``mu=0.4``, ``scale=2@pymunk``."""
    return f"{parameter}={value:g}" + (PYMUNK_SUFFIX if engine == "pymunk" else "")


@dataclass(frozen=True)
class SweepCell(Cell):
    """A benchmark cell whose test set is one axis value (``test_set`` is its
    :func:`value_label`)."""

    parameter: str = "mu"
    value: float = 0.0
    engine: str = "quasi-static"

    @property
    def base_test_set(self) -> str:
        """The benchmark's test set this value's env varies."""
        return BASE_SET + (PYMUNK_SUFFIX if self.engine == "pymunk" else "")

    def env_key(self) -> tuple:
        return (self.env_id, self.parameter, self.value, self.init, self.engine)

    def make_env(self) -> gym.Env:
        """The env of this value (:func:`make_sweep_env`)."""
        return make_sweep_env(self.parameter, self.value, self.init, self.env_id, self.engine)


def sweep_fingerprint(spec: str) -> str:
    """:func:`agents.evaluation.runner.agent_fingerprint` with the source of the code that builds a
    value's env and plays its episodes here: a stored cell is reused only while neither the
    agent, the env nor the way a value is built changed (the report's code may)."""
    source = "".join(inspect.getsource(f) for f in (_check_value, sweep_uncertainty, PinParams,
                                                     make_sweep_env, SweepCell))
    return hashlib.sha256(agent_fingerprint(spec).encode() + source.encode()).hexdigest()[:10]


def make_sweep_cells(agents: Sequence[str], grid: Mapping[str, Sequence[float]], init: str, episodes: int,
                     seed_start: int, env_id: str = ENV_ID_V2, engine: str = "quasi-static",
                     ) -> list[SweepCell]:
    """Every axis value × agent, in that order (names and values checked)."""
    if env_id not in ENV_IDS.values():
        raise ValueError(f"unknown env {env_id!r}; valid are {', '.join(ENV_IDS.values())}")
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid are {', '.join(ENGINES)}")
    (init,) = check_inits([init])
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seed_start < 0:
        raise ValueError(f"seed_start must be >= 0, got {seed_start}")
    if not agents:
        raise ValueError("no agent given")
    prints = {a: sweep_fingerprint(a) for a in agents}
    cells = []
    for parameter, values in grid.items():
        if not len(values):
            raise ValueError(f"{parameter}: no values given")
        for value in values:
            sweep_uncertainty(parameter, value)  # a bad value fails here, before any episode
            cells += [SweepCell(a, value_label(parameter, value, engine), init, episodes, seed_start,
                                prints[a], env_id, parameter, float(value), engine) for a in agents]
    return cells


def run_sweep(cells: Sequence[SweepCell], cells_dir: Path, workers: int = 1, chunk_size: int | None = None,
              progress: bool = True, log: Callable[[str], None] = print) -> dict[SweepCell, list[dict]]:
    """Rows of every cell: :func:`agents.evaluation.runner.run_cells` itself (stored cells read back,
    the others run by chunks of episodes, in ``workers`` spawned processes when more than
    one, and stored when complete), each cell on its own env (:meth:`SweepCell.make_env`)."""
    return run_cells(cells, cells_dir, workers=workers, chunk_size=chunk_size, progress=progress,
                     log=log, desc="robustness")


# ---- statistics and outputs -------------------------------------------------------------------
SUMMARY_KEYS = ("agent", "parameter", "value", "in_range", "design_set", "engine", "test_set", "init",
                "env_id", "episodes", "seed_start", "successes", "jam_free_successes", "rate", "ci95",
                "status", "jam_failures", "jammed_episodes", "fov_exits", "out_of_pushes", "agent_errors",
                "mean_pushes")
"""The keys of a cell's entry in ``summary.json``."""


def summarize_cell(cell: SweepCell, rows: Sequence[dict]) -> dict:
    """A cell's entry (:data:`SUMMARY_KEYS`): :func:`agents.evaluation.statistics.summarize`'s counts,
    the axis value and whether it lies in the agent's design set."""
    s = {**summarize(cell, rows), "parameter": cell.parameter, "value": cell.value,
         "in_range": in_range(cell.agent, cell.parameter, cell.value), "design_set": design_set(cell.agent),
         "engine": cell.engine, "env_id": cell.env_id}
    return {k: s[k] for k in SUMMARY_KEYS}


def ppo_seed_medians(summary: Sequence[dict]) -> list[dict]:
    """For each PPO training set with two or more ``ppo:<set>:seed<k>`` agents, and each axis
    value: the rate of each seed, their median and range."""
    groups: dict[tuple, dict[int, float]] = {}
    for s in summary:
        kind, train, seed = parse_spec(s["agent"])
        if kind in PPO_KINDS and seed is not None and s["rate"] is not None:
            groups.setdefault((kind, train, s["parameter"], s["value"]), {})[seed] = s["rate"]
    seeds_per_set: dict[tuple[str, str], set[int]] = {}
    for (kind, train, _, _), rates in groups.items():
        seeds_per_set.setdefault((kind, train), set()).update(rates)
    out = []
    for (kind, train, parameter, value), rates in groups.items():
        if len(seeds_per_set[kind, train]) < 2:
            continue
        out.append({"agent": f"{kind}:{train}", "train_set": train, "parameter": parameter,
                    "value": value, **spread(rates)})
    return out


def _median_agent(median: dict) -> str:
    """``ppo:<set>`` or ``ppo-v2:<set>``, the seeds' agent of a ``ppo_seed_medians`` entry."""
    return median.get("agent", f"ppo:{median['train_set']}")


def design_ranges(agents: Sequence[str], parameters: Sequence[str]) -> dict[str, dict[str, list | None]]:
    """``{parameter: {set: [low, high] or None}}`` of the agents' design sets."""
    sets = list(dict.fromkeys(s for s in map(design_set, agents) if s is not None))
    out = {}
    for p in parameters:
        out[p] = {}
        for s in sets:
            span = design_range(s, p)
            out[p][s] = None if span is None else [float(v) for v in span]
    return out


def agent_order(agent: str) -> tuple:
    """The report's order: the planners and baselines, then PPO (the benchmark's order within)."""
    return (parse_spec(agent)[0] in PPO_KINDS, _agent_order(agent))


def _pct(s: dict, v1: bool) -> str:
    if s["rate"] is None:
        return "error"
    lo, hi = s["ci95"]
    text = f"{100 * s['rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    if v1:
        text += f", jam-free {100 * s['jam_free_successes'] / s['episodes']:.0f} %"
    return text + (" *" if s["in_range"] else "")


def report_lines(doc: dict) -> list[str]:
    """The markdown report: a table per axis (rows: values, columns: agents)."""
    summary, v1 = doc["cells"], doc["env_id"] != ENV_ID_V2
    lines = ["# Robustness sweep: success against each uncertainty parameter", "",
             f"Command: `{doc['command']}`", "",
             f"Env `{doc['env_id']}` on the {doc['engine']} engine, start region `{doc['init']}`, "
             f"{doc['episodes']} episodes per cell from seed {doc['seed_start']} (common seeds: every value "
             f"and agent sees the same sensing, placement and start draws); wall time {doc['wall_s']:.0f} s "
             f"with {doc['workers']} worker(s)"
             + (f", {doc['cells_resumed']} cell(s) read back from `cells/`"
                if doc.get("cells_resumed") else "")
             + ".", "",
             "Each cell holds one parameter at the value of its row and draws everything else as in the "
             "`paper` set; the agents are the ones built or trained for their own set. Entries: success "
             "rate with its Wilson 95 % interval" + (" and the rate of successes without any jam (v1: a "
             "jam costs only its time)" if v1 else " (v2: a jammed push ends the episode as a failure)")
             + "; `*`: the value lies in the agent's design set. PPO seeds: their median in the last "
             "column.", ""]
    lines += [f"* {n}" for n in doc.get("notes", [])] + ([""] if doc.get("notes") else [])
    medians = {(_median_agent(m), m["parameter"], m["value"]): m for m in doc["ppo_seed_medians"]}
    for parameter in doc["parameters"]:
        axis = AXES[parameter]
        cells = [s for s in summary if s["parameter"] == parameter]
        if not cells:
            continue
        agents = sorted(dict.fromkeys(s["agent"] for s in cells), key=agent_order)
        trains = sorted({k[0] for k in medians if k[1] == parameter})
        ranges = ", ".join(f"`{s}` {'none' if r is None else f'[{r[0]:g}, {r[1]:g}]'}"
                           for s, r in doc["design_ranges"][parameter].items())
        lines += [f"## {parameter}: {axis.label}", "",
                  f"{axis.description[0].upper()}{axis.description[1:]}; design ranges: {ranges}.", "",
                  "| value | " + " | ".join(agents) + "".join(f" | {t} median" for t in trains) + " |",
                  "|---|" + "---|" * (len(agents) + len(trains))]
        for value in sorted(dict.fromkeys(s["value"] for s in cells)):
            row = {s["agent"]: s for s in cells if s["value"] == value}
            entries = [_pct(row[a], v1) if a in row else "-" for a in agents]
            entries += [f"{100 * medians[(t, parameter, value)]['median']:.0f} %"
                        if (t, parameter, value) in medians else "-" for t in trains]
            lines.append(f"| {value:g} | " + " | ".join(entries) + " |")
        lines += ["", *[f"![{p}]({p})" for p in doc["plots"] if p == f"{parameter}.png"], ""]
    return lines


def _plot_axis(doc: dict, parameter: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    cells = [s for s in doc["cells"] if s["parameter"] == parameter and s["rate"] is not None]
    agents = sorted(dict.fromkeys(s["agent"] for s in cells), key=agent_order)
    values = sorted({s["value"] for s in cells})
    span = (values[-1] - values[0]) or 1.0
    fig, ax = plt.subplots(figsize=(7.2, 4.4))
    colors = plt.get_cmap("tab10")
    shades = {"nominal": "0.2", "paper": "0.5", "2x": "tab:purple", "4x": "tab:brown"}
    for name, r in doc["design_ranges"][parameter].items():
        if r is None:
            continue
        hi = min(r[1], values[-1] + 0.05 * span)
        if hi - r[0] > 1e-12:
            ax.axvspan(r[0], hi, color=shades.get(name, "0.6"), alpha=0.15, lw=0, label=f"{name} set")
        else:
            ax.axvline(r[0], color=shades.get(name, "0.6"), alpha=0.5, lw=3, label=f"{name} set")
    groups: dict[str, list[str]] = {}
    for a in agents:
        kind, train, seed = parse_spec(a)
        key = f"{kind}:{train}" if kind in PPO_KINDS and seed is not None else a
        groups.setdefault(key, []).append(a)
    for j, (key, members) in enumerate(groups.items()):
        color = colors(j % 10)
        offset = (j - (len(groups) - 1) / 2) * 0.006 * span
        if len(members) > 1:
            for a in members:
                pts = sorted((s["value"], 100 * s["rate"]) for s in cells if s["agent"] == a)
                ax.plot([x + offset for x, _ in pts], [y for _, y in pts], color=color, lw=0.7, alpha=0.45)
            med = [m for m in doc["ppo_seed_medians"] if _median_agent(m) == key
                   and m["parameter"] == parameter]
            med.sort(key=lambda m: m["value"])
            ax.plot([m["value"] + offset for m in med], [100 * m["median"] for m in med], "o-", color=color,
                    lw=2.2, ms=4, label=f"{key}: median of {len(members)} seeds (thin: each seed)")
            continue
        pts = sorted((s["value"], s) for s in cells if s["agent"] == key)
        xs = np.array([x + offset for x, _ in pts])
        ys = np.array([100 * s["rate"] for _, s in pts])
        lo = np.array([max(0.0, y - 100 * s["ci95"][0]) for y, (_, s) in zip(ys, pts, strict=True)])
        hi = np.array([max(0.0, 100 * s["ci95"][1] - y) for y, (_, s) in zip(ys, pts, strict=True)])
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o-", color=color, lw=1.6, ms=4, capsize=3, label=key)
    ax.set_xlabel(AXES[parameter].label)
    ax.set_ylabel("success rate (%), Wilson 95 % interval")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="best")
    episodes = "/".join(map(str, sorted({s["episodes"] for s in cells})))
    ax.set_title(f"Success against {parameter} ({doc['env_id'].split('/')[-1]}, {doc['engine']}, "
                 f"init {doc['init']}, {episodes} episodes per point)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, results: Mapping[SweepCell, list[dict]], meta: dict, plots: bool = True) -> dict:
    """Write ``summary.json`` (``meta``, the cells, the PPO seed medians, the design ranges),
    ``episodes.csv.gz`` (every row), ``report.md`` and (``plots``) ``<parameter>.png`` per axis
    into ``out``; returns the summary object."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = [summarize_cell(cell, rows) for cell, rows in results.items()]
    parameters = list(dict.fromkeys(c.parameter for c in results))
    agents = list(dict.fromkeys(c.agent for c in results))
    doc = {**meta, "parameters": parameters, "cells": summary, "ppo_seed_medians": ppo_seed_medians(summary),
           "design_ranges": design_ranges(agents, parameters), "plots": []}
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        for p in parameters:
            _plot_axis(doc, p, out / f"{p}.png")
            doc["plots"].append(f"{p}.png")
    (out / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    write_rows(out / "episodes.csv.gz", [row for rows in results.values() for row in rows])
    (out / "report.md").write_text("\n".join(report_lines(doc)) + "\n")
    return doc
