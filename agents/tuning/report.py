"""A sweep's report: ``results/sweeps/<study>/`` from a study in its storage (``--report``).

What :func:`write_report` writes (``trials.csv``, ``trials.md``, ``best_config.yaml``, the
plots and ``README.md``) is read from the study alone, from any machine that reaches its
storage; running the study (the objective, pruning, workers) is :mod:`agents.tuning.sweeps`',
opening its storage :mod:`agents.tuning.storage`'. Split from them so that each module is
one concern.
"""

from __future__ import annotations

import copy
import json
import math
import os
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import optuna
import yaml
from optuna.trial import TrialState

from agents.tuning.config import Param, _store, apply_params
from agents.tuning.storage import is_rdb_url, open_storage, safe_url
from agents.tuning.sweeps import WORKER_STATES, worker_state

__all__ = ["trial_rows", "running_trials", "best_config", "write_report"]


def _params_of(sweep: Mapping) -> dict[str, Param]:
    out = {}
    for spec in sweep["params"]:
        spec = dict(spec)
        name = spec.pop("name")
        if spec["type"] == "categorical":
            stored, encoded = _store(spec["choices"], name)
            out[name] = Param(name, "categorical", choices=stored, encoded=encoded)
        else:
            out[name] = Param(
                name, spec["type"], low=spec["low"], high=spec["high"], log=spec["log"], step=spec.get("step")
            )
    return out


def _markdown_table(rows: list[dict], columns: list[str]) -> str:
    def cell(v):
        if isinstance(v, float):
            return "" if math.isnan(v) else f"{v:.4g}"
        return "" if v is None else str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def trial_rows(study: optuna.Study) -> tuple[list[dict], list[str]]:
    """One row per trial: number, state, objective, success rate, return, params, timing."""
    sweep = study.user_attrs.get("sweep") or {"params": []}
    params = _params_of(sweep)
    rows = []
    for t in study.get_trials(deepcopy=False):
        row = {
            "number": t.number,
            "state": t.state.name,
            "objective": t.value,
            "success_rate": t.user_attrs.get("success_rate"),
            "mean_return": t.user_attrs.get("mean_return"),
        }
        for name, p in params.items():
            row[name] = (
                json.dumps(p.decode(t.params[name])) if name in t.params and p.encoded else t.params.get(name)
            )
        runs = t.user_attrs.get("runs") or []
        row["seeds_success"] = " ".join(f"{r['seed']}:{r['success_rate']:.3f}" for r in runs)
        row["retry_of"] = t.user_attrs.get("retry_of")
        row["pruned_at"] = json.dumps(t.user_attrs["pruned_at"]) if "pruned_at" in t.user_attrs else None
        row["duration_s"] = t.duration.total_seconds() if t.duration is not None else None
        row["worker"] = t.user_attrs.get("worker")
        rows.append(row)
    columns = [
        "number",
        "state",
        "objective",
        "success_rate",
        "mean_return",
        *params,
        "seeds_success",
        "retry_of",
        "pruned_at",
        "duration_s",
        "worker",
    ]
    return rows, columns


def running_trials(study: optuna.Study) -> list[str]:
    """One line per RUNNING trial: its number, worker and whether the worker is alive."""
    lines = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        state = worker_state(t)
        record = t.user_attrs["process"] if state != "unrecorded" else None
        worker = f"{record['host']}:{record['pid']}" if record is not None else None
        started = f", started {t.datetime_start:%Y-%m-%d %H:%M:%S}" if t.datetime_start else ""
        lines.append(f"trial {t.number} (worker {worker or '?'}{started}): {state}, {WORKER_STATES[state]}")
    return lines


def best_config(study: optuna.Study) -> tuple[dict, optuna.trial.FrozenTrial]:
    """The base training config with the best trial's values, its own evaluation block and
    full ``n_timesteps`` (a ready ``configs/ppo`` file), and the best trial."""
    sweep = study.user_attrs["sweep"]
    params = _params_of(sweep)
    best = study.best_trial
    values = {name: p.decode(best.params[name]) for name, p in params.items() if name in best.params}
    raw = apply_params(sweep["base_raw"], sweep["env_id"], values)
    if sweep.get("base_eval_raw") is None:
        raw.pop("evaluation", None)
    else:
        raw["evaluation"] = copy.deepcopy(sweep["base_eval_raw"])
    return raw, best


def _varying_params(study: optuna.Study, complete: list) -> list[str]:
    names = sorted({k for t in complete for k in t.params})
    return [n for n in names if len({json.dumps(t.params.get(n)) for t in complete}) > 1]


def _load_reported_study(study_name: str, storage_url: str) -> optuna.Study:
    """The study to report on; ``ValueError`` when the storage has no such study (a missing
    journal file is not created)."""
    storage = open_storage(storage_url)
    try:
        return optuna.load_study(study_name=study_name, storage=storage)
    except KeyError:
        names = optuna.get_all_study_names(storage)
        raise ValueError(f"no study {study_name!r} in {safe_url(storage_url)}; it holds {names}") from None


def _write_trial_tables(out: Path, study: optuna.Study, study_name: str, header: str) -> list[dict]:
    """``trials.csv`` and ``trials.md``; returns the rows (:func:`trial_rows`)."""
    import pandas as pd

    rows, columns = trial_rows(study)
    pd.DataFrame(rows, columns=columns).to_csv(out / "trials.csv", index=False)
    (out / "trials.md").write_text(
        f"# Trials of study `{study_name}`\n\n{header}\n\n" + _markdown_table(rows, columns)
    )
    return rows


def _running_lines(study: optuna.Study, study_name: str, log: Callable[[str], None] | None) -> list[str]:
    """The README's lines on the RUNNING trials (none when there are none), also said to ``log``."""
    running = running_trials(study)
    lines = []
    if running:
        lines += [f"{len(running)} trial(s) RUNNING, as of this report:", ""]
        lines += [f"- {line}" for line in running] + [""]
        if log is not None:
            log(f"{len(running)} trial(s) of study {study_name!r} RUNNING:")
            for line in running:
                log(f"  {line}")
    return lines


def _sweep_lines(sweep: Mapping | None) -> list[str]:
    """The README's description of the sweep: its base config, budget, seeds and objective."""
    if sweep is None:
        return []
    seeds = sweep["train_seeds"]
    return [
        f"Base config `{sweep['base']}` ({sweep['env_id']}), {sweep['n_timesteps']} timesteps per run, "
        f"training seeds {seeds if seeds is not None else 'searched'}, {sweep['episodes']} held-out "
        f"evaluation episodes per run. Objective: success_rate + {sweep['return_weight']:g} · "
        f"tanh(mean_return / {sweep['return_scale']:g}), means over the training seeds.",
        "",
    ]


def _write_best_config(
    out: Path, study: optuna.Study, study_name: str, sweep: Mapping | None, complete: list, command: str
) -> list[str]:
    """``best_config.yaml`` (checked as a training config) when a trial is complete; returns
    the README's lines on it."""
    if not (complete and sweep is not None):
        return ["No complete trial yet: no best config.", ""]
    raw, best = best_config(study)
    from agents.config import load_config

    load_config(raw)  # the best config is a valid training config
    text = (
        f"# Best trial {best.number} of sweep {study_name!r}: objective {best.value:.4f}, mean success "
        f"{best.user_attrs.get('success_rate', float('nan')):.3f} over training seeds "
        f"{[r['seed'] for r in best.user_attrs.get('runs', [])]} at {sweep['n_timesteps']} timesteps.\n"
        f"# Written by `{command}`; n_timesteps is the base config's full budget.\n"
    )
    (out / "best_config.yaml").write_text(text + yaml.safe_dump(raw, sort_keys=False))
    return [
        f"Best trial: {best.number}, objective {best.value:.4f}, success rate "
        f"{best.user_attrs.get('success_rate', float('nan')):.3f}, mean return "
        f"{best.user_attrs.get('mean_return', float('nan')):.3f}; config `best_config.yaml`.",
        "",
    ]


def _save_plot(ax, path: Path) -> None:
    """Save one of Optuna's matplotlib plots at the report's size and close it."""
    import matplotlib.pyplot as plt

    ax.figure.set_size_inches(7, 4)
    ax.figure.tight_layout()
    ax.figure.savefig(path, dpi=120)
    plt.close(ax.figure)


def _plot_history(out: Path, study: optuna.Study, complete: list) -> list[str]:
    """``optimization_history.png`` when a trial is complete; returns the README's lines on it."""
    from optuna.visualization import matplotlib as ovm

    if not complete:
        return []
    _save_plot(ovm.plot_optimization_history(study), out / "optimization_history.png")
    return ["Optimization history: `optimization_history.png`.", ""]


def _plot_importances(out: Path, study: optuna.Study, complete: list) -> list[str]:
    """``param_importances.png`` and their table when at least 2 complete trials' parameters
    vary; returns the README's lines on them (or on why there are none)."""
    from optuna.visualization import matplotlib as ovm

    varying = _varying_params(study, complete)
    if not (len(complete) >= 2 and varying):
        return [
            f"No parameter importances: they need at least 2 complete trials whose parameters vary "
            f"({len(complete)} complete, varying: {varying or 'none'}).",
            "",
        ]
    importances = optuna.importance.get_param_importances(study, params=varying)
    _save_plot(ovm.plot_param_importances(study, params=varying), out / "param_importances.png")
    return [
        f"Parameter importances (Optuna's fANOVA over {len(complete)} complete trials; "
        "`param_importances.png`"
        + ("; with this few trials only a rough guide" if len(complete) < 10 else "")
        + "):",
        "",
        _markdown_table(
            [{"param": k, "importance": v} for k, v in importances.items()], ["param", "importance"]
        ),
    ]


def write_report(
    study_name: str,
    storage_url: str,
    out_root: str | os.PathLike = "results/sweeps",
    command: str | None = None,
    log: Callable[[str], None] | None = print,
) -> Path:
    """Write ``<out_root>/<study>/``: ``trials.csv``, ``trials.md``, ``best_config.yaml``,
    ``optimization_history.png``, ``param_importances.png`` and ``README.md``.

    :param log: where to say which trials are RUNNING and whether their workers are alive
        (also written to the README).
    :raises ValueError: when the storage has no such study (a missing journal file is not
        created).
    """
    if not is_rdb_url(storage_url) and not Path(storage_url).is_file():
        raise ValueError(
            f"no study {study_name!r}: its storage, the journal file {storage_url!r}, does not exist "
            "(a sweep's journal is <output_dir>/<study>/optuna.journal; name another with --storage)"
        )
    import matplotlib

    matplotlib.use("Agg")

    study = _load_reported_study(study_name, storage_url)
    out = Path(out_root) / study_name
    out.mkdir(parents=True, exist_ok=True)
    command = command or f"scripts/sweep.py --report {study_name} --storage {safe_url(storage_url)}"
    header = f"Written by `{command}`."

    rows = _write_trial_tables(out, study, study_name, header)
    states = {s.name: sum(r["state"] == s.name for r in rows) for s in TrialState}
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    sweep = study.user_attrs.get("sweep")
    lines = [
        f"# Sweep `{study_name}`",
        "",
        header,
        "",
        "Trials by state: " + ", ".join(f"{k} {v}" for k, v in states.items() if v) + ".",
        "",
    ]
    lines += _running_lines(study, study_name, log)
    lines += _sweep_lines(sweep)

    for path in (out / "best_config.yaml", out / "optimization_history.png", out / "param_importances.png"):
        path.unlink(missing_ok=True)
    lines += _write_best_config(out, study, study_name, sweep, complete, command)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        lines += _plot_history(out, study, complete)
        lines += _plot_importances(out, study, complete)
    lines += [
        "Files: `trials.csv` and `trials.md` (every trial), `best_config.yaml` (a ready `configs/ppo` "
        "file), the plots above.",
        "",
    ]
    (out / "README.md").write_text("\n".join(lines))
    return out
