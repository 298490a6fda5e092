"""Sweeps on Optuna (agents/tuning/: sweeps.py, storage.py, report.py; scripts/sweep.py).

The workers' tests run real training (``configs/ppo/smoke.yaml``, a few seconds per run)
in separate processes: on the default journal file, and on a real PostgreSQL server
(tests/postgres.py) where one worker is killed mid-trial. The logic of pruning, seeds,
grids and Ctrl-C is tested in-process with a stand-in for ``train`` that reports chosen
success rates.

"Every trial exactly once COMPLETE", as checked here: the study's trial numbers are
0..N-1, each once; every trial is COMPLETE except trials that a worker's death left
behind, which are FAIL; each FAIL trial has exactly one retry (a trial whose
``failed_trial`` system attribute names it) and that retry is COMPLETE; and the COMPLETE
trials, each identified by its original number (the retried one's for a retry), are
distinct and as many as the study's cap. One exception is allowed, and none is expected:
when two workers ask for a trial within the same few milliseconds as the cap fills, the
later trial is marked FAIL with ``over_cap`` before it trains anything (agents/tuning/sweeps.py,
"The cap"); such a trial must have no run folder and no retry.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from agents.training import load_config
from agents.tuning import config as sweep_config
from agents.tuning import report as sweep_report
from agents.tuning import storage as sweep_storage
from agents.tuning import sweeps
from meso_gym.schema import ConfigError, field_docs

REPO = Path(__file__).resolve().parents[1]
SMOKE_BASE = REPO / "configs" / "ppo" / "smoke.yaml"
SCRIPT = REPO / "scripts" / "sweep.py"


def _report(storage: str, out: Path, cwd: Path) -> subprocess.CompletedProcess:
    """``scripts/sweep.py --report smoke`` on ``storage`` into ``out``, as a user runs it."""
    return subprocess.run([sys.executable, str(SCRIPT), "--report", "smoke", "--storage", storage,
                           "--out", str(out)], capture_output=True, text=True, cwd=cwd)


optuna.logging.set_verbosity(optuna.logging.WARNING)


def sweep_dict(tmp_path: Path, **changes) -> dict:
    """The smoke sweep, with absolute paths into ``tmp_path``, and ``changes`` applied."""
    raw = yaml.safe_load((REPO / "configs" / "sweeps" / "smoke.yaml").read_text())
    raw["base"] = str(SMOKE_BASE)
    raw["output_dir"] = str(tmp_path / "runs")
    for key, value in changes.items():
        if value is None:
            raw.pop(key, None)
        else:
            raw[key] = value
    return raw


def write_sweep(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep_dict(tmp_path, **changes)))
    return path


class StandIn:
    """A stand-in for :func:`agents.training.train`: reports ``rate(hyperparams, seed)`` at
    each of three evaluations and returns it; records its calls."""

    def __init__(self, rate, interrupt_on_call: int | None = None):
        self.rate, self.interrupt_on_call = rate, interrupt_on_call
        self.calls: list[dict] = []

    def __call__(self, config, *, out_dir, seed, n_timesteps, on_eval, progress):
        cfg = load_config(config)
        self.calls.append({"hp": cfg.hyperparams, "seed": seed, "out_dir": Path(out_dir)})
        if self.interrupt_on_call is not None and len(self.calls) == self.interrupt_on_call:
            raise KeyboardInterrupt
        Path(out_dir).mkdir(parents=True)
        rate = self.rate(cfg.hyperparams, seed)
        for t in (0, n_timesteps // 2, n_timesteps):
            on_eval(t, {"success_rate": rate, "mean_return": 10.0 * rate, "mean_length": 5.0})
        return {
            "success_rate": rate,
            "mean_return": 10.0 * rate,
            "timesteps": n_timesteps,
            "wall_s": 0.0,
            "out_dir": str(out_dir),
        }


def check_exactly_once(study: optuna.Study, n_trials: int) -> dict[int, optuna.trial.FrozenTrial]:
    """Assert the module docstring's "every trial exactly once COMPLETE"; returns the
    COMPLETE trial of each original number."""
    trials = study.get_trials(deepcopy=False)
    assert sorted(t.number for t in trials) == list(range(len(trials)))
    retries = {}
    for t in trials:
        origin = t.system_attrs.get("failed_trial")
        if origin is not None:
            retries.setdefault(origin, []).append(t)
    done = {}
    for t in trials:
        assert t.state in (TrialState.COMPLETE, TrialState.FAIL), (t.number, t.state)
        if t.state == TrialState.FAIL and t.user_attrs.get("over_cap"):
            assert "out_dir" not in t.user_attrs and t.number not in retries, t.number
            continue
        if t.state == TrialState.FAIL:
            assert [r.state for r in retries.get(t.number, [])] == [TrialState.COMPLETE], t.number
            continue
        origin = t.system_attrs.get("failed_trial", t.number)
        assert origin not in done, f"trial {origin} completed twice"
        done[origin] = t
    assert len(done) == n_trials
    return done


# ---- config --------------------------------------------------------------------------------------
def test_smoke_config_loads():
    config = sweep_config.load_sweep_config(REPO / "configs" / "sweeps" / "smoke.yaml")
    assert config.name == "smoke" and config.n_trials == 4 and config.train_seeds == (0,)
    assert config.env_id == load_config(SMOKE_BASE).env_id
    arch = next(p for p in config.params if p.name == "policy_kwargs.net_arch")
    assert arch.encoded and [arch.decode(c) for c in arch.choices] == [[16, 16], [32, 32]]
    assert config.base_raw["evaluation"]["episodes"] == 5


def test_paper_config_loads():
    paper = REPO / "configs" / "sweeps" / "paper.yaml"
    config = sweep_config.load_sweep_config(paper)
    assert len(config.train_seeds) >= 2
    assert config.base_raw[config.env_id]["env_kwargs"]["uncertainty"] == "paper"


BAD = [
    ({"colour": 1}, "sweep.colour"),
    ({"base": "configs/ppo/nope.yaml"}, "base"),
    ({"n_trials": 0}, "n_trials"),
    ({"train_seeds": [0, 0]}, "train_seeds"),
    ({"sampler": {"type": "annealing"}}, "sampler.type"),
    ({"sampler": {"type": "random", "n_startup_trials": 3}}, "sampler.n_startup_trials"),
    ({"pruner": {"type": "median", "patience": 2}}, "pruner.patience"),
    ({"heartbeat": {"interval_s": 5, "grace_s": 5}}, "heartbeat.grace_s"),
    ({"objective": {"return_weight": 0.5}}, "objective.return_weight"),
    ({"evaluation": {"episodes": 0}}, "evaluation"),
    ({"search_space": {"gamma": {"type": "float", "low": 0.99, "high": 0.9}}}, "search_space.gamma.high"),
    (
        {"search_space": {"learning_rate": {"type": "float", "low": 0.0, "high": 1e-3, "log": True}}},
        "search_space.learning_rate.low",
    ),
    ({"search_space": {"n_epochs": {"type": "int", "low": 1.5, "high": 4}}}, "search_space.n_epochs.low"),
    ({"search_space": {"gamma": {"type": "normal", "low": 0.9, "high": 0.99}}}, "search_space.gamma.type"),
    ({"search_space": {"gamma": {"type": "categorical", "choices": []}}}, "search_space.gamma.choices"),
    ({"search_space": {"gamma": {"type": "float", "low": 0.9, "high": 1.5}}}, "search_space.gamma"),
    ({"search_space": {"colour": {"type": "int", "low": 1, "high": 3}}}, "search_space.colour"),
    ({"search_space": {"n_timesteps": {"type": "int", "low": 1, "high": 3}}}, "search_space.n_timesteps"),
    ({"grid": {"gamma": [0.9, 0.95]}}, "search_space"),
    ({"search_space": None, "grid": {"gamma": [0.9, 0.9]}, "sampler": {"type": "grid"}}, "grid.gamma"),
    ({"search_space": None, "grid": {"seed": [0, 1]}, "sampler": {"type": "grid"}}, "train_seeds"),
    ({"search_space": None, "grid": {"gamma": [0.9]}}, "sampler.type"),
]


@pytest.mark.parametrize(("changes", "key"), BAD, ids=[k for _, k in BAD])
def test_malformed_config_names_the_key(tmp_path, changes, key):
    with pytest.raises(ValueError, match=f"sweep config key '{key}'"):
        sweep_config.load_sweep_config(sweep_dict(tmp_path, **changes))


def test_a_sweep_files_error_names_the_file_the_key_and_what_it_must_be(tmp_path):
    for changes, message in [
        ({"colour": 1}, r"sweep config file '.*sweep\.yaml': sweep config key 'sweep\.colour': is unknown "
                        r"\(unknown key\(s\) \['colour'\] in sweep; valid keys are \['base', 'study'"),
        ({"n_trials": "four"}, r"sweep\.yaml.*'n_trials': must be a positive integer or null, got 'four'"),
        ({"pruner": {"type": "percentile", "percentile": 150}},
         r"sweep\.yaml.*'pruner\.percentile': must be a finite number > 0\.0 and < 100\.0, got 150"),
        ({"heartbeat": {"interval_s": 0}}, r"sweep\.yaml.*'heartbeat\.interval_s': must be a positive int"),
    ]:
        with pytest.raises(ConfigError, match=message):
            sweep_config.load_sweep_config(write_sweep(tmp_path, **changes))


@pytest.mark.parametrize("schema", sweep_config.SCHEMAS, ids=lambda s: s.__name__)
def test_every_sweep_config_key_is_documented(schema):
    assert schema.__doc__ and all(doc.strip() for doc in field_docs(schema).values()), field_docs(schema)


def test_the_config_names_stay_importable_from_sweeps():
    from agents.tuning.config import Param, SweepConfig, apply_params, load_sweep_config

    assert load_sweep_config is sweep_config.load_sweep_config and SweepConfig is sweep_config.SweepConfig
    assert Param is sweep_config.Param and apply_params is sweep_config.apply_params


def test_malformed_config_cli(tmp_path):
    path = write_sweep(tmp_path, n_trials=-3)
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(path)], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 2
    assert "sweep config key 'n_trials'" in done.stderr


def test_objective_success_first_return_breaks_ties(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path))
    one_episode = 1.0 / (config.episodes * len(config.train_seeds))
    assert config.objective_value(one_episode, -1e9) > config.objective_value(0.0, 1e9)
    assert config.objective_value(0.4, 5.0) > config.objective_value(0.4, 4.0)
    assert config.objective_value(0.4, 0.0) == pytest.approx(0.4)


def test_apply_params_sets_dotted_paths(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path))
    raw = sweep_config.apply_params(
        config.base_raw,
        config.env_id,
        {"env_kwargs.success_reward": 3.0, "policy_kwargs.net_arch": [8], "gamma": 0.9},
    )
    block = raw[config.env_id]
    assert block["env_kwargs"]["success_reward"] == 3.0 and block["env_kwargs"]["uncertainty"] == "paper"
    assert block["policy_kwargs"]["net_arch"] == [8] and block["gamma"] == 0.9
    assert config.base_raw[config.env_id]["gamma"] == 0.95  # the base is not changed
    with pytest.raises(ValueError, match="gamma"):
        sweep_config.apply_params(config.base_raw, config.env_id, {"gamma.x": 1})


# ---- the objective, pruning, grid, Ctrl-C (stand-in train) -------------------------------------------
def test_trial_averages_its_training_seeds(tmp_path):
    config = sweep_config.load_sweep_config(
        sweep_dict(
            tmp_path, train_seeds=[0, 1], n_trials=2, objective={"return_weight": 1e-3, "return_scale": 10.0}
        )
    )
    stand_in = StandIn(lambda hp, seed: 0.2 + 0.4 * seed)
    study = sweeps.run_worker(config, str(tmp_path / "j.log"), create=True, train_fn=stand_in, progress=False)
    done = check_exactly_once(study, 2)
    for t in done.values():
        assert t.user_attrs["success_rate"] == pytest.approx(0.4)
        assert t.value == pytest.approx(config.objective_value(0.4, 4.0))
        assert [r["seed"] for r in t.user_attrs["runs"]] == [0, 1]
    assert [c["out_dir"] for c in stand_in.calls] == [
        tmp_path / "runs" / "smoke" / f"trial_{n}" / f"seed{s}" for n in (0, 1) for s in (0, 1)
    ]
    # each trial trained its own sampled values
    for call, t in zip(stand_in.calls[::2], done.values(), strict=True):
        assert call["hp"]["learning_rate"] == t.params["learning_rate"]
        assert call["hp"]["policy_kwargs"]["net_arch"] == json.loads(t.params["policy_kwargs.net_arch"])
    # pruning sees the i-th evaluation of the k-th seed at step k * S + i
    S = config.evals_per_run
    assert S == 2048 // 1024 + 3
    assert sorted(done[0].intermediate_values) == [0, 1, 2, S, S + 1, S + 2]


def test_median_pruner_stops_a_poor_trial(tmp_path):
    config = sweep_config.load_sweep_config(
        sweep_dict(
            tmp_path,
            n_trials=4,
            search_space={"learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3}},
            pruner={"type": "median", "n_startup_trials": 2, "n_warmup_evals": 0},
        )
    )
    storage = str(tmp_path / "j.log")
    study = sweeps.create_study(config, sweep_storage.open_storage(storage))
    for lr in (5e-4, 6e-4, 1e-4, 9e-4):
        study.enqueue_trial({"learning_rate": lr})
    stand_in = StandIn(lambda hp, seed: hp["learning_rate"] * 1000 / 10)  # 0.05 .. 0.09
    study = sweeps.run_worker(config, storage, train_fn=stand_in, progress=False, create=True)
    states = [t.state for t in study.get_trials()]
    assert states == [TrialState.COMPLETE, TrialState.COMPLETE, TrialState.PRUNED, TrialState.COMPLETE]
    pruned = study.trials[2]
    assert pruned.user_attrs["pruned_at"] == {"seed": 0, "timesteps": 0}
    assert len(stand_in.calls) == 4


def test_grid_runs_each_combination_once(tmp_path):
    grid = {"env_kwargs.uncertainty": ["nominal", "paper"], "seed": [0, 1]}
    config = sweep_config.load_sweep_config(
        sweep_dict(
            tmp_path,
            search_space=None,
            grid=grid,
            train_seeds=None,
            sampler={"type": "grid", "seed": 3},
            n_trials=None,
            pruner={"type": "none"},
        )
    )
    assert config.n_trials == 4 and config.train_seeds is None
    stand_in = StandIn(lambda hp, seed: 0.1 * seed)
    study = sweeps.run_worker(config, str(tmp_path / "j.log"), create=True, train_fn=stand_in, progress=False)
    check_exactly_once(study, 4)
    trained = sorted((c["hp"]["env_kwargs"]["uncertainty"], c["seed"]) for c in stand_in.calls)
    assert trained == [("nominal", 0), ("nominal", 1), ("paper", 0), ("paper", 1)]
    assert sorted((t.params["env_kwargs.uncertainty"], t.params["seed"]) for t in study.trials) == trained


def test_ctrl_c_requeues_the_trial_and_the_same_command_continues(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path, n_trials=3))
    storage = str(tmp_path / "j.log")
    with pytest.raises(sweeps.SweepInterrupted) as info:
        sweeps.run_worker(
            config,
            storage,
            create=True,
            train_fn=StandIn(lambda hp, s: 0.5, interrupt_on_call=2),
            progress=False,
        )
    assert info.value.requeued == 1
    study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(storage))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE, TrialState.FAIL, TrialState.WAITING]
    assert study.trials[2].params == study.trials[1].params
    study = sweeps.run_worker(
        config, storage, create=True, train_fn=StandIn(lambda hp, s: 0.5), progress=False
    )
    done = check_exactly_once(study, 3)
    assert done[1].number == 2 and done[1].user_attrs["retry_of"] == 1
    # a finished study runs nothing more
    again = StandIn(lambda hp, s: 0.5)
    sweeps.run_worker(config, storage, create=True, train_fn=again, progress=False)
    assert again.calls == []


def test_study_from_another_config_is_refused(tmp_path):
    storage = str(tmp_path / "j.log")
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path))
    sweeps.create_study(config, sweep_storage.open_storage(storage))
    other = sweep_config.load_sweep_config(sweep_dict(tmp_path, n_timesteps=1024))
    with pytest.raises(ValueError, match="another sweep config.*n_timesteps"):
        sweeps.create_study(other, sweep_storage.open_storage(storage))


def test_report_with_one_trial_has_no_importances(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path, n_trials=1))
    storage = str(tmp_path / "j.log")
    sweeps.run_worker(config, storage, create=True, train_fn=StandIn(lambda hp, s: 0.25), progress=False)
    out = sweep_report.write_report("smoke", storage, tmp_path / "results", command="test")
    assert "No parameter importances" in (out / "README.md").read_text()
    assert not (out / "param_importances.png").exists() and (out / "optimization_history.png").is_file()
    best = load_config(yaml.safe_load((out / "best_config.yaml").read_text()))
    assert best.evaluation["episodes"] == 5 and best.n_timesteps == load_config(SMOKE_BASE).n_timesteps


# ---- dead workers, restarted studies (stand-in train) ----------------------------------------------
def _dead_pid() -> int:
    """The PID of a process that has ended (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    assert proc.wait() == 0
    return proc.pid


def _running_trial(study: optuna.Study, record: dict | None) -> optuna.trial.FrozenTrial:
    """A RUNNING trial of ``study`` (with sampled params) whose worker record is ``record``."""
    trial = study.ask({"learning_rate": optuna.distributions.FloatDistribution(1e-4, 1e-3, log=True)})
    if record is not None:
        trial.set_user_attr("process", {**record, "trial": trial.number})
        trial.set_user_attr("worker", f"{record['host']}:{record['pid']}")
    return sweeps._frozen(study, trial.number)


def test_worker_state_tells_dead_reused_and_foreign_pids(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path))
    study = sweeps.create_study(config, sweep_storage.open_storage(str(tmp_path / "j.log")))
    me = sweeps.process_record(0)
    assert me["pid"] == os.getpid() and me["start_ticks"] is not None  # Linux: /proc
    cases = {
        "alive": me,
        "gone": {**me, "pid": _dead_pid(), "start_ticks": None},
        # this PID, but a process started at another time: the PID was reused
        "reused": {**me, "start_ticks": me["start_ticks"] - 1},
        "elsewhere": {**me, "host": me["host"] + "-other"},
        "unrecorded": None,
    }
    trials = {name: _running_trial(study, record) for name, record in cases.items()}
    states = {name: sweeps.worker_state(t) for name, t in trials.items()}
    assert states == {
        "alive": "alive",
        "gone": "gone",
        "reused": "gone",
        "elsewhere": "elsewhere",
        "unrecorded": "unrecorded",
    }
    # a retry inherits its failed trial's record, which does not count for the retry
    inherited = study.ask()
    inherited.set_user_attr("process", {**me, "pid": _dead_pid(), "trial": trials["alive"].number})
    assert sweeps.worker_state(sweeps._frozen(study, inherited.number)) == "unrecorded"


def test_lost_trial_on_the_journal_is_failed_and_retried_once(tmp_path):
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path, n_trials=2))
    storage = str(tmp_path / "j.log")
    study = sweeps.create_study(config, sweep_storage.open_storage(storage))
    lost = _running_trial(study, {**sweeps.process_record(0), "pid": _dead_pid(), "start_ticks": None})
    # the report flags it, and changes nothing
    said = []
    out = sweep_report.write_report("smoke", storage, tmp_path / "results", command="test", log=said.append)
    readme = (out / "README.md").read_text()
    assert f"trial {lost.number} (worker {lost.user_attrs['worker']}" in readme and "gone" in readme
    assert said[0] == "1 trial(s) of study 'smoke' RUNNING:" and "gone" in said[1]
    assert sweeps._frozen(study, lost.number).state == TrialState.RUNNING
    # a second process's storage fails it first: this one finds nothing to do
    other = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(storage))
    assert sweeps.recover_lost_trials(other, config.heartbeat) == [lost.number]
    assert sweeps.recover_lost_trials(study, config.heartbeat) == []
    waiting = study.get_trials(states=(TrialState.WAITING,))
    assert [t.system_attrs["failed_trial"] for t in waiting] == [lost.number]
    assert waiting[0].params == lost.params
    # a worker then runs the retry and the one trial left, and nothing twice
    stand_in = StandIn(lambda hp, s: 0.5)
    study = sweeps.run_worker(config, storage, create=True, train_fn=stand_in, progress=False)
    done = check_exactly_once(study, 2)
    assert done[lost.number].user_attrs["retry_of"] == lost.number
    assert len(stand_in.calls) == 2


def test_worker_at_the_cap_recovers_a_trial_lost_meanwhile(tmp_path):
    # a stand-in whose first call leaves a RUNNING trial of a dead worker behind, as a worker
    # killed beside this one does: this worker must retry it, not stop at the cap
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path, n_trials=2))
    storage = str(tmp_path / "j.log")
    dead = {**sweeps.process_record(0), "pid": _dead_pid(), "start_ticks": None}
    lost = []
    inner = StandIn(lambda hp, s: 0.5)

    def stand_in(config, **kwargs):
        if not lost:
            study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(storage))
            lost.append(_running_trial(study, dead).number)
        return inner(config, **kwargs)

    study = sweeps.run_worker(config, storage, create=True, train_fn=stand_in, progress=False)
    done = check_exactly_once(study, 2)
    assert done[lost[0]].user_attrs["retry_of"] == lost[0] and len(inner.calls) == 2


def test_restarted_study_with_old_run_folders_is_one_clear_error(tmp_path):
    path = write_sweep(tmp_path, n_trials=1)
    config = sweep_config.load_sweep_config(path)
    storage = tmp_path / "runs" / "smoke" / "optuna.journal"
    sweeps.run_worker(config, str(storage), create=True, train_fn=StandIn(lambda hp, s: 0.5), progress=False)
    storage.unlink()  # the study is deleted, its run folders stay
    with pytest.raises(ValueError, match="has no trial of") as info:
        sweeps.run_worker(
            config, str(storage), create=True, train_fn=StandIn(lambda hp, s: 0.5), progress=False
        )
    study_dir = tmp_path / "runs" / "smoke"
    assert "(trial_0): left by an earlier study" in str(info.value)
    assert f"rm -r {study_dir}/trial_*" in str(info.value)
    # the script says the same, once, with no traceback (each worker used to crash in train)
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(path), "--no-progress"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert f"rm -r {study_dir}/trial_*" in done.stderr
    # once they are deleted the study runs; a study's own folders are no obstacle to resuming it
    shutil.rmtree(study_dir / "trial_0")
    study = sweeps.run_worker(
        config, str(storage), create=True, train_fn=StandIn(lambda hp, s: 0.5), progress=False
    )
    check_exactly_once(study, 1)
    sweeps.check_run_folders(study, study_dir, str(storage))


def test_report_of_a_missing_study_creates_nothing(tmp_path):
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--report", "nosuch"], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 2, done.stderr
    assert "no study 'nosuch'" in done.stderr and "runs/sweeps/nosuch/optuna.journal" in done.stderr
    assert list(tmp_path.iterdir()) == []
    # a journal that exists but holds another study: named, and nothing written
    storage = str(tmp_path / "j.log")
    config = sweep_config.load_sweep_config(sweep_dict(tmp_path))
    sweeps.create_study(config, sweep_storage.open_storage(storage))
    with pytest.raises(ValueError, match=r"no study 'nosuch' in .*j\.log; it holds \['smoke'\]"):
        sweep_report.write_report("nosuch", storage, tmp_path / "results")
    assert not (tmp_path / "results").exists()


# ---- storage -----------------------------------------------------------------------------------------
def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_storage_is_a_clear_error(tmp_path):
    url = f"postgresql+psycopg://sweeper:secret@127.0.0.1:{_closed_port()}/optuna"
    with pytest.raises(sweep_storage.StorageError, match="cannot open storage") as info:
        sweep_storage.open_storage(url)
    assert "secret" not in str(info.value)
    with pytest.raises(sweep_storage.StorageError, match="driver is not installed"):
        sweep_storage.open_storage("mysql+mysqldb://u@127.0.0.1/db")
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(write_sweep(tmp_path)), "--storage", url],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert done.returncode == 2
    assert "error: cannot open storage" in done.stderr and "secret" not in done.stderr


def test_rdb_worker_needs_the_study_created(tmp_path, postgres_url):
    path = write_sweep(tmp_path)
    run = [sys.executable, str(SCRIPT), str(path), "--storage", postgres_url, "--no-progress"]
    done = subprocess.run(run, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2 and "does not exist" in done.stderr and "--create" in done.stderr
    done = subprocess.run(run + ["--create"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(postgres_url))
    assert study.user_attrs["sweep"]["n_timesteps"] == 2048 and study.trials == []


_AT_ONCE = """
import sys, time
from agents.tuning import config as sweep_config
from agents.tuning import storage as sweep_storage
from agents.tuning import sweeps
url, start_at, path = sys.argv[1], float(sys.argv[2]), sys.argv[3]
config = sweep_config.load_sweep_config(path)
while time.time() < start_at:  # every process past its imports, then all at the same moment
    pass
sweeps.create_study(config, sweep_storage.open_storage(url, config.heartbeat))
print(f"ready {time.time() - start_at:.3f} s after the start")
"""


def test_storages_opened_all_at_once_on_a_fresh_database(tmp_path, postgres_url):
    """Four processes open the storage and create the study at the same instant on an empty
    database (without the advisory lock, most of them died with ``duplicate key value
    violates unique constraint "pg_type_typname_nsp_index"``): all succeed, one study."""
    path = write_sweep(tmp_path)
    start_at = time.time() + 8.0  # past the imports of four processes on a loaded machine
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _AT_ONCE, postgres_url, str(start_at), str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=tmp_path,
        )
        for _ in range(4)
    ]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, outs
    storage = sweep_storage.open_storage(postgres_url)
    assert optuna.get_all_study_names(storage) == ["smoke"]
    assert optuna.load_study(study_name="smoke", storage=storage).user_attrs["sweep"]["name"] == "smoke"

# ---- workers (real training) ---------------------------------------------------------------------------
FAST = {"n_timesteps": 1024, "evaluation": {"episodes": 3, "freq": 512}}
"""A smaller budget for the workers' tests (each trial one training run of about a second)."""


def _worker(path: Path, storage: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(SCRIPT), str(path), "--storage", storage, "--no-progress"],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(proc: subprocess.Popen, timeout: float = 240) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out
    return out


def test_two_workers_on_the_local_journal(tmp_path):
    path = write_sweep(tmp_path, n_trials=4, **FAST)
    storage = str(tmp_path / "runs" / "smoke" / "optuna.journal")
    workers = [_worker(path, storage, tmp_path) for _ in range(2)]
    for w in workers:
        _finish(w)
    study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(storage))
    done = check_exactly_once(study, 4)
    assert sum(not t.user_attrs.get("over_cap") for t in study.trials) == 4
    for n, t in done.items():
        run_dir = tmp_path / "runs" / "smoke" / f"trial_{n}" / "seed0"
        assert (
            json.loads((run_dir / "summary.json").read_text())["success_rate"] == t.user_attrs["success_rate"]
        )
        assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    done_report = _report(storage, tmp_path / "results", tmp_path)
    assert done_report.returncode == 0, done_report.stderr
    out = tmp_path / "results" / "smoke"
    best = max(done.values(), key=lambda t: t.value)
    config = load_config(yaml.safe_load((out / "best_config.yaml").read_text()))
    assert config.hyperparams["learning_rate"] == best.params["learning_rate"]
    assert config.hyperparams["policy_kwargs"]["net_arch"] == json.loads(
        best.params["policy_kwargs.net_arch"]
    )
    assert "--report smoke" in (out / "best_config.yaml").read_text().splitlines()[1]
    assert len((out / "trials.csv").read_text().strip().splitlines()) == 1 + 4
    assert (out / "optimization_history.png").is_file() and (out / "param_importances.png").is_file()


def test_four_workers_started_at_once_on_a_fresh_database_all_run(tmp_path, postgres_url):
    """What a job array runs on each of four machines, started together on an empty
    database: create the study (if missing), then work. Every worker runs, every trial once."""
    # a short heartbeat: a worker at the cap polls the trials still running at its interval
    heartbeat = {"interval_s": 1, "grace_s": 20, "max_retry": 3}
    path = write_sweep(tmp_path, n_trials=4, heartbeat=heartbeat, **FAST)
    sweep = f"{sys.executable} {SCRIPT} {path} --storage {postgres_url}"
    workers = [
        subprocess.Popen(
            ["sh", "-c", f"{sweep} --create && {sweep} --no-progress"],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(4)
    ]
    outs = [_finish(w) for w in workers]
    assert all("is ready in" in out for out in outs), outs
    study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(postgres_url))
    check_exactly_once(study, 4)


def _journal_study(storage: str, proc: subprocess.Popen, timeout: float) -> optuna.Study:
    """The study on the journal file ``storage``, once the worker ``proc`` has created it."""
    deadline = time.monotonic() + timeout
    while not Path(storage).exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    return optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(storage))


def _wait_mid_trial(study: optuna.Study, proc: subprocess.Popen, timeout: float = 120) -> int:
    """The number of a trial that ``proc`` runs, once its training evaluated at least once
    and has not finished."""
    deadline = time.monotonic() + timeout
    while True:
        assert time.monotonic() < deadline and proc.poll() is None, "the worker never ran a trial"
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            run_dir = Path(t.user_attrs.get("out_dir") or "/nonexistent") / "seed0"
            if (
                t.user_attrs.get("worker", "").endswith(f":{proc.pid}")
                and (run_dir / "evaluations.jsonl").is_file()
                and not (run_dir / "summary.json").exists()
            ):
                return t.number
        time.sleep(0.1)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_stops_a_worker_cleanly(tmp_path, signum):
    # a trial long enough that the signal lands inside it (the first evaluation comes
    # at 512 steps, the trial would run on to 16384); the study is left resumable: the
    # trial FAIL, its retry waiting
    path = write_sweep(tmp_path, n_trials=2, n_timesteps=16384, evaluation={"episodes": 3, "freq": 512})
    storage = str(tmp_path / "j.log")
    worker = _worker(path, storage, tmp_path)
    study = _journal_study(storage, worker, timeout=60)
    number = _wait_mid_trial(study, worker)
    worker.send_signal(signum)
    out, _ = worker.communicate(timeout=60)
    assert worker.returncode == 130, out
    assert f"trial {number} is queued again" in out and "Traceback" not in out
    states = {t.number: t.state for t in study.get_trials(deepcopy=False)}
    assert states[number] == TrialState.FAIL
    assert [t.system_attrs.get("failed_trial") for t in study.trials if t.state == TrialState.WAITING] == [
        number
    ]


def test_killed_worker_trial_is_retried_on_the_journal(tmp_path):
    path = write_sweep(tmp_path, n_trials=2, **FAST)
    storage = str(tmp_path / "runs" / "smoke" / "optuna.journal")
    victim = _worker(path, storage, tmp_path)
    study = _journal_study(storage, victim, timeout=120)
    killed = _wait_mid_trial(study, victim)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait(timeout=30)
    assert victim.returncode == -signal.SIGKILL
    # the report flags the trial left RUNNING, and its worker gone
    report = _report(storage, tmp_path / "r", tmp_path)
    assert report.returncode == 0, report.stderr
    assert f"trial {killed} (worker {socket.gethostname()}:{victim.pid}" in report.stdout
    assert "gone" in report.stdout and "RUNNING" in (tmp_path / "r" / "smoke" / "README.md").read_text()
    # a worker started again marks it FAIL, queues it and runs it: every trial once
    survivor = _worker(path, storage, tmp_path)
    out = _finish(survivor)
    assert f"trial {killed}: its worker {socket.gethostname()}:{victim.pid} is gone" in out
    done = check_exactly_once(study, 2)
    trials = study.get_trials(deepcopy=False)
    assert [t.number for t in trials if t.state == TrialState.FAIL] == [killed]
    retry = done[killed]
    assert retry.user_attrs["retry_of"] == killed and retry.params == trials[killed].params
    assert retry.user_attrs["worker"].endswith(f":{survivor.pid}")


def test_killed_worker_trial_is_retried_on_postgres(tmp_path, postgres_url):
    path = write_sweep(
        tmp_path, n_trials=3, heartbeat={"interval_s": 1, "grace_s": 2, "max_retry": 3}, **FAST
    )
    subprocess.run(
        [sys.executable, str(SCRIPT), str(path), "--storage", postgres_url, "--create"],
        check=True,
        capture_output=True,
        cwd=tmp_path,
    )
    study = optuna.load_study(study_name="smoke", storage=sweep_storage.open_storage(postgres_url))
    survivor, victim = _worker(path, postgres_url, tmp_path), _worker(path, postgres_url, tmp_path)
    killed = _wait_mid_trial(study, victim)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait(timeout=30)
    assert victim.returncode == -signal.SIGKILL
    _finish(survivor)
    done = check_exactly_once(study, 3)
    trials = study.get_trials(deepcopy=False)
    assert [t.number for t in trials if t.state == TrialState.FAIL and not t.user_attrs.get("over_cap")] == [
        killed
    ]
    retry = done[killed]
    assert retry.number != killed and retry.user_attrs["retry_of"] == killed
    assert retry.params == trials[killed].params
    assert retry.user_attrs["worker"].endswith(f":{survivor.pid}")
