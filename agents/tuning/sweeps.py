"""Training config sweeps on Optuna: objective, pruning, storage, workers.

A sweep config (``configs/sweeps/<name>.yaml``) names a base training config and what to
vary in its env-id block; its format, schema and checks are :mod:`agents.tuning.config`'s
(:func:`~agents.tuning.config.load_sweep_config`).

**The objective** of a trial (maximized) is

    success_rate + return_weight · tanh(mean_return / return_scale)

where ``success_rate`` and ``mean_return`` are the means over the trial's training seeds
of the final evaluation that :func:`agents.training.train` runs on the config's fixed
held-out evaluation seeds (``seed_start + i``, ``i < episodes``). The return term only
breaks ties: its whole range, ``2 · return_weight``, must stay below one evaluation
episode's worth of success rate, ``1 / (episodes · len(train_seeds))`` (checked on load).

**Pruning** sees ``eval/success_rate`` of every periodic evaluation, reported at step
``k · S + i`` for the i-th evaluation (from 0) of the k-th training seed, where
``S = n_timesteps // evaluation.freq + 3`` bounds the evaluations of one run. Trials are
so compared evaluation by evaluation of the same seed: evaluations fall on rollout ends
(``n_steps · n_envs``), so their timesteps differ between trials whose rollouts differ.
``n_warmup_evals`` (Optuna's ``n_warmup_steps``) counts evaluations of the first seed.
Optuna's median pruner stops a trial whose best value so far is below the median of
the complete trials' values at the same step.

**The cap** (``n_trials``) counts the study's trials that are complete, pruned, running
or waiting (Optuna's ``MaxTrialsCallback`` with those states): trials under way count, so
several workers together do not overshoot it. A trial that starts when the trials
numbered before it already fill the cap stops its worker without training (it is marked
FAIL with ``over_cap`` set); that happens only when workers ask within milliseconds.

**Dead workers**: on an RDB storage (PostgreSQL) every running trial beats a heartbeat;
a trial whose heartbeat is older than ``grace_s`` is marked FAIL and a copy with the same
parameters is queued (Optuna's ``RetryHeartbeatStaleTrialCallback``), which the next
worker to ask runs. A worker that reaches the cap keeps watching the trials still
running elsewhere until they finish or are retried, so the last worker standing also runs
the retries. Optuna's journal file storage (the one-machine default) has no heartbeat;
instead each trial records its worker's host, PID and process start time (user attribute
``process``), and a worker, when it starts and after each trial, marks FAIL every RUNNING
trial whose worker ran on this host and is gone (no such PID, a zombie, or a new process
under a reused PID), and queues its retry the same way. At the cap, a journal worker waits
for the trials that live workers on this host still run, so it also runs their retries.
A worker killed between starting a trial and recording itself (milliseconds) leaves a
RUNNING trial that no worker can judge; ``--report`` lists every RUNNING trial and whether
its worker is alive. Ctrl-C (or SIGTERM) marks the trial in progress FAIL and queues its
retry at once, so running the same command again continues the study.

**Workers started all at once** on a fresh database take turns creating Optuna's tables
and the study (:mod:`agents.tuning.storage`, where a study is stored).

**Run folders** belong to the study's trials: a worker refuses to start when
``<output_dir>/<study>/`` holds a ``trial_<n>`` folder that the study has no trial for (left
by an earlier study of the same name whose storage was deleted), naming what to delete.
"""

from __future__ import annotations

import copy
import json
import os
import socket
import time
import warnings
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import optuna
from optuna.trial import TrialState

from agents.tuning.config import SweepConfig, apply_params
from agents.tuning.storage import _creating, is_rdb_url, open_storage, safe_url

__all__ = [
    "COUNTED_STATES", "SweepInterrupted", "worker_id", "process_record", "WORKER_STATES",
    "worker_state", "recover_lost_trials", "make_sampler", "make_pruner", "create_study", "load_study",
    "check_run_folders", "TrainFn", "TrialObjective", "run_worker"
]

COUNTED_STATES = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING)
"""Trial states that count toward a study's cap: done, or under way."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped a worker; ``requeued`` is the trial queued again, if any."""

    def __init__(self, requeued: int | None):
        super().__init__(requeued)
        self.requeued = requeued


class _OverCap(Exception):
    """A trial asked after the study's cap was filled by trials numbered before it."""


# ---- samplers and pruners --------------------------------------------------------------------
def worker_id() -> str:
    """``host:pid`` of this process (recorded on each trial it runs)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _process_stat(pid: int) -> tuple[str, int] | None:
    """``(state, start_ticks)`` of a process from ``/proc/<pid>/stat`` (fields 3 and 22:
    its state letter and its start time in clock ticks since boot), or None where there is
    no such file (no such process, or no ``/proc``)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) ", comm may hold spaces
    return fields[0], int(fields[19])


def process_record(number: int) -> dict:
    """What a trial records of the worker that runs it (user attribute ``process``):
    ``host``, ``pid``, ``start_ticks`` (the process's start in clock ticks since boot, to
    tell a reused PID; None without ``/proc``) and ``trial``, the trial's number (a retry
    inherits its failed trial's attributes, so a record counts only on its own trial)."""
    stat = _process_stat(os.getpid())
    return {
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "start_ticks": stat[1] if stat is not None else None,
        "trial": int(number),
    }


def _pid_alive(pid: int, start_ticks: int | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, under another user
    stat = _process_stat(pid)
    if stat is None:
        return True  # no /proc to look further
    state, ticks = stat
    return state not in ("Z", "X") and (start_ticks is None or ticks == start_ticks)


WORKER_STATES = {
    "alive": "its worker is alive on this host",
    "gone": "its worker is gone (the next worker started on this host marks it FAIL and queues it again)",
    "elsewhere": "its worker ran on another host (not checked from here)",
    "unrecorded": "no worker recorded (killed as the trial started?)",
}
"""What :func:`worker_state` says of a RUNNING trial's worker, in words (for reports)."""


def worker_state(trial: optuna.trial.FrozenTrial) -> str:
    """A key of :data:`WORKER_STATES`: whether the worker that runs ``trial`` is alive."""
    record = trial.user_attrs.get("process")
    if not isinstance(record, Mapping) or record.get("trial") != trial.number:
        return "unrecorded"
    if record.get("host") != socket.gethostname():
        return "elsewhere"
    return "alive" if _pid_alive(int(record["pid"]), record.get("start_ticks")) else "gone"


def recover_lost_trials(
    study: optuna.Study, heartbeat: Mapping, log: Callable[[str], None] | None = None
) -> list[int]:
    """Mark FAIL each RUNNING trial whose worker ran on this host and is gone, and queue its
    retry (as a stale heartbeat does: a WAITING copy whose ``failed_trial`` names it, at most
    ``heartbeat['max_retry']`` times). Of several workers that find the same trial, only the
    one whose FAIL the storage takes queues it.

    :returns: the numbers of the trials marked FAIL.
    """
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if worker_state(t) != "gone":
            continue
        try:
            # the storage itself, as optuna.storages.fail_stale_trials does: study.tell would
            # also run the sampler's after_trial, which may stop an optimize loop (GridSampler)
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue  # another worker failed it first
        frozen = _frozen(study, t.number)
        _retry_callback(heartbeat)(study, copy.deepcopy(frozen))
        failed.append(t.number)
        if log is not None:
            record = t.user_attrs["process"]
            log(
                f"trial {t.number}: its worker {record['host']}:{record['pid']} is gone; "
                "marked FAIL and queued again"
            )
    return failed


def make_sampler(config: SweepConfig) -> optuna.samplers.BaseSampler:
    """The config's sampler. A given seed is mixed with this worker's ``host:pid`` so that
    workers of one study draw different points (same seeds would repeat each other's)."""
    s = config.sampler
    seed = s.get("seed")
    if seed is not None:
        seed = int(np.random.SeedSequence([int(seed), zlib.crc32(worker_id().encode())]).generate_state(1)[0])
    if s["type"] == "grid":
        grid = {p.name: list(p.choices) for p in config.params}
        return optuna.samplers.GridSampler(grid, seed=seed)
    if s["type"] == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=seed,
            n_startup_trials=s.get("n_startup_trials", 10),
            multivariate=s.get("multivariate", False),
        )


def make_pruner(config: SweepConfig) -> optuna.pruners.BasePruner:
    """The config's pruner (on the intermediate ``eval/success_rate``)."""
    p = config.pruner
    if p["type"] == "none":
        return optuna.pruners.NopPruner()
    kwargs = {"n_startup_trials": p.get("n_startup_trials", 5), "n_warmup_steps": p.get("n_warmup_evals", 0)}
    if p["type"] == "percentile":
        return optuna.pruners.PercentilePruner(p["percentile"], **kwargs)
    return optuna.pruners.MedianPruner(**kwargs)


# ---- studies -----------------------------------------------------------------------------------
def _retry_callback(heartbeat: Mapping) -> optuna.storages.RetryHeartbeatStaleTrialCallback:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=heartbeat["max_retry"])


def _diff_keys(a, b, prefix="") -> list[str]:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += _diff_keys(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def create_study(config: SweepConfig, storage, name: str | None = None) -> optuna.Study:
    """Create the study (once), recording the sweep config in its user attributes.

    :raises ValueError: when a study of that name exists already with another config.
    """
    name = name or config.name

    def make() -> optuna.Study:
        study = optuna.create_study(
            study_name=name,
            storage=storage,
            direction="maximize",
            sampler=make_sampler(config),
            pruner=make_pruner(config),
            load_if_exists=True,
        )
        return _check_study(study, config)

    # several processes creating it at once take turns (agents.tuning.storage)
    url = storage.url if isinstance(storage, optuna.storages.RDBStorage) else ""
    return _creating(url, make)


def load_study(
    config: SweepConfig, storage, name: str | None = None, *, create: bool = False
) -> optuna.Study:
    """Load the study a worker joins; ``create`` creates it when missing (the one-machine default).

    :raises ValueError: when it does not exist (and ``create`` is false), optimizes the other
        direction, or was created from another sweep config.
    """
    name = name or config.name
    if create:
        return create_study(config, storage, name)
    try:
        study = optuna.load_study(
            study_name=name, storage=storage, sampler=make_sampler(config), pruner=make_pruner(config)
        )
    except KeyError:
        raise ValueError(
            f"study {name!r} does not exist in this storage; create it once with "
            f"`scripts/sweep.py CONFIG --storage URL --study {name} --create` "
            f"(or `optuna create-study --direction maximize`)"
        ) from None
    return _check_study(study, config)


def _check_study(study: optuna.Study, config: SweepConfig) -> optuna.Study:
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise ValueError(f"study {study.study_name!r} minimizes; a sweep maximizes its objective")
    mine = json.loads(json.dumps(config.to_dict()))
    stored = study.user_attrs.get("sweep")
    if stored is None:
        study.set_user_attr("sweep", mine)
    else:
        diff = [k for k in _diff_keys(stored, mine) if k != "name"]
        if diff:
            raise ValueError(
                f"study {study.study_name!r} was created from another sweep config (it differs at "
                f"{', '.join(diff[:5])}); run the same config, or choose another --study name"
            )
    return study


def check_run_folders(study: optuna.Study, study_dir: Path, storage_url: str) -> None:
    """Refuse run folders ``<study_dir>/trial_<n>`` that none of the study's trials wrote
    (left by an earlier study of the same name whose storage was deleted): each trial
    would fail on its non-empty folder.

    :raises ValueError: naming the folders to delete.
    """
    if not study_dir.is_dir():
        return
    owned = {
        t.number
        for t in study.get_trials(deepcopy=False)
        if Path(t.user_attrs.get("out_dir") or "").name == f"trial_{t.number}"
    }
    folders = sorted(
        (p for p in study_dir.glob("trial_*") if p.is_dir() and p.name[len("trial_") :].isdigit()),
        key=lambda p: int(p.name[len("trial_") :]),
    )
    foreign = [p for p in folders if int(p.name[len("trial_") :]) not in owned]
    if not foreign:
        return
    what = f"{study_dir}/trial_*" if len(foreign) == len(folders) else " ".join(str(p) for p in foreign)
    raise ValueError(
        f"{study_dir}/ holds {len(foreign)} run folder(s) that study {study.study_name!r} in "
        f"{safe_url(storage_url)} has no trial of ({', '.join(p.name for p in foreign[:5])}"
        f"{', ...' if len(foreign) > 5 else ''}): left by an earlier study of that name whose "
        f"storage was deleted? Delete them (rm -r {what}) or move them away, or run under "
        "another --study name"
    )


# ---- the objective ---------------------------------------------------------------------------
def _frozen(study: optuna.Study, number: int, trials: list | None = None) -> optuna.trial.FrozenTrial:
    """The study's trial of that number."""
    for t in trials if trials is not None else study.get_trials(deepcopy=False):
        if t.number == number:
            return t
    raise KeyError(f"study {study.study_name!r} has no trial {number}")


TrainFn = Callable[..., dict]


class TrialObjective:
    """The objective of one worker: trains each of a trial's seeds and returns the
    objective (see the module docstring).

    :param train_fn: :func:`agents.training.train` (or a function with its signature).
    """

    def __init__(
        self,
        config: SweepConfig,
        n_trials: int,
        study_dir: Path,
        train_fn: TrainFn | None = None,
        progress: bool = False,
        log: Callable[[str], None] = print,
    ):
        self.config, self.n_trials, self.study_dir = config, n_trials, Path(study_dir)
        self.train_fn = train_fn
        self.progress, self.log = progress, log
        self.current: int | None = None
        self.worker = worker_id()

    def _check_cap(self, trial: optuna.Trial) -> None:
        trials = trial.study.get_trials(deepcopy=False)
        if "failed_trial" in _frozen(trial.study, trial.number, trials).system_attrs:
            return  # a retry takes the place of its failed trial, which no longer counts
        ahead = sum(t.number < trial.number and t.state in COUNTED_STATES for t in trials)
        if ahead >= self.n_trials:
            trial.set_user_attr("over_cap", True)
            trial.study.stop()
            raise _OverCap(f"the study's {self.n_trials} trials are done or under way")

    def __call__(self, trial: optuna.Trial) -> float:
        self.current = trial.number
        trial.set_user_attr("process", process_record(trial.number))  # first: see recover_lost_trials
        self._check_cap(trial)
        cfg = self.config
        values = {p.name: p.suggest(trial) for p in cfg.params}
        seeds = cfg.seeds or (int(values["seed"]),)
        raw = apply_params(cfg.base_raw, cfg.env_id, values)
        trial_dir = self.study_dir / f"trial_{trial.number}"
        trial.set_user_attr("worker", self.worker)
        trial.set_user_attr("out_dir", str(trial_dir))
        trial.set_user_attr("runs", [])  # a retry starts afresh (it inherits its failed trial's attributes)
        retried = _frozen(trial.study, trial.number).system_attrs.get("failed_trial")
        if retried is not None:
            trial.set_user_attr("retry_of", int(retried))
        from agents.signals import signals_deferred

        train = self.train_fn
        if train is None:
            from agents.training import train
        stride = cfg.evals_per_run
        runs = []
        for k, seed in enumerate(seeds):
            evals = [0]  # evaluations so far of this seed's run

            def on_eval(timesteps: int, metrics: dict, k=k, evals=evals) -> None:
                # a Ctrl-C or SIGTERM inside a storage write (the journal file's lock) would
                # leave the storage locked: it lands after the write
                with signals_deferred():
                    trial.report(float(metrics["success_rate"]), k * stride + min(evals[0], stride - 1))
                    prune = trial.should_prune()
                    if prune:
                        trial.set_user_attr("pruned_at", {"seed": seeds[k], "timesteps": int(timesteps)})
                evals[0] += 1
                if prune:
                    raise optuna.TrialPruned(
                        f"eval/success_rate {metrics['success_rate']:.3f} at "
                        f"{timesteps} steps of seed {seeds[k]}"
                    )

            summary = train(
                raw,
                out_dir=trial_dir / f"seed{seed}",
                seed=int(seed),
                n_timesteps=cfg.n_timesteps,
                on_eval=on_eval,
                progress=self.progress,
            )
            runs.append(
                {
                    "seed": int(seed),
                    "success_rate": float(summary["success_rate"]),
                    "mean_return": float(summary["mean_return"]),
                    "timesteps": int(summary["timesteps"]),
                    "wall_s": float(summary["wall_s"]),
                }
            )
            trial.set_user_attr("runs", runs)
        success = float(np.mean([r["success_rate"] for r in runs]))
        ret = float(np.mean([r["mean_return"] for r in runs]))
        trial.set_user_attr("success_rate", success)
        trial.set_user_attr("mean_return", ret)
        return cfg.objective_value(success, ret)


class _ProgressCallback:
    """A tqdm bar over the study's finished trials (all workers'), with the best value."""

    def __init__(self, study: optuna.Study, total: int, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(
            total=total,
            desc=f"sweep {study.study_name}",
            unit="trial",
            disable=not enabled,
            dynamic_ncols=True,
        )
        self.update(study)

    def update(self, study: optuna.Study) -> None:
        finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED))
        self.bar.n = min(len(finished), self.bar.total)
        done = [t for t in finished if t.state == TrialState.COMPLETE]
        if done:
            best = max(done, key=lambda t: t.value)
            self.bar.set_postfix(best=f"{best.value:.3f} (#{best.number})", refresh=False)
        self.bar.refresh()

    def __call__(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        if trial.state == TrialState.COMPLETE:
            line = (
                f"trial {trial.number}: objective {trial.value:.4f}, success "
                f"{trial.user_attrs.get('success_rate', float('nan')):.3f}, params {trial.params}"
            )
        else:
            line = f"trial {trial.number}: {trial.state.name.lower()}"
        self.bar.write(line)
        self.update(study)

    def close(self) -> None:
        self.bar.close()


def run_worker(
    config: SweepConfig,
    storage_url: str,
    *,
    study_name: str | None = None,
    n_trials: int | None = None,
    create: bool = False,
    train_fn: TrainFn | None = None,
    progress: bool = True,
    poll_s: float | None = None,
) -> optuna.Study:
    """Run trials of the study until it has ``n_trials`` (default: the config's) trials
    done or under way; on a storage with a heartbeat, then wait for the other workers'
    running trials and run any retries they leave.

    :param create: create the study when missing (the default journal storage does this).
    :raises SweepInterrupted: on Ctrl-C, after queueing a retry of the interrupted trial.
    """
    name = study_name or config.name
    cap = int(n_trials if n_trials is not None else config.n_trials)
    if cap < 1:
        raise ValueError(f"n_trials must be a positive integer, got {cap!r}")
    storage = open_storage(storage_url, config.heartbeat)
    study = load_study(config, storage, name, create=create)
    study_dir = Path(config.output_dir) / name
    check_run_folders(study, study_dir, storage_url)
    objective = TrialObjective(config, cap, study_dir, train_fn=train_fn, log=print)
    bar = _ProgressCallback(study, cap, progress)

    def recover(study: optuna.Study, trial: optuna.trial.FrozenTrial | None = None) -> None:
        recover_lost_trials(study, config.heartbeat, log=bar.bar.write)

    callbacks = [recover, optuna.study.MaxTrialsCallback(cap, states=COUNTED_STATES), bar]
    heartbeat = is_rdb_url(storage_url)  # workers open RDB storages with a heartbeat
    poll = poll_s if poll_s is not None else (config.heartbeat["interval_s"] if heartbeat else 1.0)
    try:
        while True:
            recover(study)
            counted = study.get_trials(deepcopy=False, states=COUNTED_STATES)
            if len(counted) < cap or any(t.state == TrialState.WAITING for t in counted):
                # MaxTrialsCallback counts waiting trials too: come back for each of them
                study.optimize(objective, callbacks=callbacks, catch=(_OverCap,), gc_after_trial=True)
                continue
            # the cap is reached: watch the trials still running elsewhere until they end, or
            # their workers die and they are retried (a stale heartbeat; a PID gone on this host)
            if heartbeat:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    optuna.storages.fail_stale_trials(study)
            pending = [
                t
                for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING))
                # without a heartbeat only a live worker on this host can be watched
                if heartbeat or t.state == TrialState.WAITING or worker_state(t) == "alive"
            ]
            if not pending:
                break
            if not any(t.state == TrialState.WAITING for t in pending):
                time.sleep(poll)
    except KeyboardInterrupt:
        requeued = None
        if objective.current is not None:
            frozen = _frozen(study, objective.current)
            if frozen.state == TrialState.FAIL and not frozen.user_attrs.get("over_cap"):
                _retry_callback(config.heartbeat)(study, copy.deepcopy(frozen))
                requeued = frozen.number
        raise SweepInterrupted(requeued) from None
    finally:
        bar.close()
    return study
