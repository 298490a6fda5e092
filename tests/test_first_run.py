"""First runs: every user-facing script, run as a user runs it, on an empty compile cache.

Issue 26: the README's main command crashed on an empty numba cache (each benchmark
worker died with ``RuntimeError: Cannot set NUMBA_NUM_THREADS to a different value once
the threads have been launched``), and no test ran the scripts themselves from scratch.
Here each script runs in a subprocess (``sys.executable scripts/<name>.py``, from the
repository root, with ``PYTHONPATH`` at this checkout) with tiny arguments and its output
in ``tmp_path``, and must exit 0 and write sane figures: a planner mostly succeeds,
random mostly fails, no agent errors.

The tests share one compile cache, empty when the first test starts, so that the compile
is paid once in the file. They run in file order: the two-worker benchmark (the run that
failed) first, on the empty cache; the others then compile only what it did not (the
sysid, ODE and timing code) and load the rest.

In a checkout where nothing was compiled yet (a fresh clone, as in CI) that cache is the
checkout's own, numba's default next to the sources, and ``tests/conftest.py`` runs this
file first: the first run is then exactly a new user's, and the rest of the suite loads
what it compiled instead of compiling it again. Anywhere else it is an empty
``NUMBA_CACHE_DIR`` of its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from script_module import load_script

ROOT = Path(__file__).resolve().parents[1]
FIRST_COMPILE_TIMEOUT_S = 900
"""Generous: the first test compiles every kernel the agents use (about 150 s on 2 cores)."""
TIMEOUT_S = 600
EXPENSIVE_TIMEOUT_S = 900
"""``scripts/benchmark_env.py --smoke``: what it compiles beyond the first test, when it runs alone."""


@dataclass
class FirstRun:
    """The shared, initially empty numba cache and the environment of every script run."""

    cache: Path
    env: dict[str, str]


def cached_files(cache: Path) -> list[Path]:
    """numba's index and data files under ``cache``."""
    return [p for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc")]


PACKAGE = ROOT / "meso_gym"
"""Where numba keeps the checkout's own cache (``__pycache__`` beside each source)."""


@pytest.fixture(scope="module")
def first_run(tmp_path_factory) -> FirstRun:
    path = os.environ.get("PYTHONPATH")
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg",
               # this checkout's packages, also where another one is installed editable
               PYTHONPATH=os.pathsep.join([str(ROOT), path]) if path else str(ROOT))
    if not os.environ.get("NUMBA_CACHE_DIR") and not cached_files(PACKAGE):  # a fresh clone
        return FirstRun(PACKAGE, env)
    cache = tmp_path_factory.mktemp("numba_cache")
    return FirstRun(cache, dict(env, NUMBA_CACHE_DIR=str(cache)))


def run_script(first_run: FirstRun, script: str, *args,
               timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    """``scripts/<script>`` with ``args`` from the repository root; fails with the tails of
    its output unless it exits 0."""
    command = [sys.executable, f"scripts/{script}", *map(str, args)]
    done = subprocess.run(command, cwd=ROOT, env=first_run.env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, (f"{' '.join(command)} exited {done.returncode}\n--- stdout (tail)\n"
                                  f"{done.stdout[-3000:]}\n--- stderr (tail)\n{done.stderr[-6000:]}")
    return done


def cells_by_key(summary: dict) -> dict[tuple[str, str], dict]:
    """The summary's cells by (agent, init)."""
    return {(c["agent"], c["init"]): c for c in summary["cells"]}


# ---- the benchmark: two workers first, on the empty cache ------------------------------------
def test_benchmark_with_two_workers_on_an_empty_cache(first_run, tmp_path):
    assert not cached_files(first_run.cache), "the first test must start on an empty cache"
    out = tmp_path / "benchmark"
    run_script(first_run, "benchmark.py", "--workers", 2, "--agents", "planner:paper,hybrid:paper,random",
               "--test-sets", "paper", "--init", "paper", "--episodes", 6, "--no-plots", "--out", out,
               timeout=FIRST_COMPILE_TIMEOUT_S)
    assert cached_files(first_run.cache), "the scripts did not compile into NUMBA_CACHE_DIR"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["workers"] == 2 and summary["plots"] == []
    cells = cells_by_key(summary)
    assert set(cells) == {("planner:paper", "paper"), ("hybrid:paper", "paper"), ("random", "paper")}
    assert all(c["episodes"] == 6 and c["agent_errors"] == 0 for c in cells.values())
    assert cells["planner:paper", "paper"]["rate"] >= 0.75
    assert cells["hybrid:paper", "paper"]["rate"] >= 0.5  # a learned agent (PPO, torch) in the workers
    assert cells["random", "paper"]["rate"] <= 0.5
    assert (out / "episodes.csv").is_file() and (out / "report.md").is_file()


def test_benchmark_with_one_worker_and_plots(first_run, tmp_path):
    out = tmp_path / "benchmark"
    done = run_script(first_run, "benchmark.py", "--workers", 1, "--agents", "planner:paper,random",
                      "--test-sets", "paper", "--init", "paper,wide", "--episodes", 4, "--out", out)
    summary = json.loads((out / "summary.json").read_text())
    cells = cells_by_key(summary)
    assert len(cells) == 4 and all(c["agent_errors"] == 0 for c in cells.values())
    assert cells["planner:paper", "paper"]["rate"] >= 0.75
    assert cells["random", "paper"]["rate"] <= 0.5 and cells["random", "wide"]["rate"] <= 0.5
    assert summary["plots"] and all((out / name).stat().st_size > 0 for name in summary["plots"])
    assert "| planner:paper | paper | paper | 4 |" in done.stdout


# ---- evaluations -------------------------------------------------------------------------------
def test_evaluate_planner(first_run, tmp_path):
    run_script(first_run, "evaluate_planner.py", "--uncertainty", "paper", "--episodes", 3,
               "--workers", 2, "--out", tmp_path)
    rows = {r["init"]: r for r in json.loads((tmp_path / "planner_eval.json").read_text())["results"]}
    assert set(rows) == {"paper", "wide"}
    assert all(r["episodes"] == 3 and "agent error" not in r["failures"] for r in rows.values())
    assert rows["paper"]["success_rate"] >= 2 / 3
    assert (tmp_path / "planner_eval.md").is_file()


def test_evaluate_ppo_on_the_committed_models(first_run, tmp_path):
    best = ROOT / "models" / "ppo" / "paper" / "best.json"
    committed, written_ns = best.read_bytes(), best.stat().st_mtime_ns
    run_script(first_run, "evaluate_ppo.py", "--sets", "paper", "--inits", "paper", "--episodes", 2,
               "--workers", 1, "--out", tmp_path, "--env", "v1")  # the env the models trained on
    # another --out leaves the committed selection alone; its own is the same seed
    assert best.read_bytes() == committed and best.stat().st_mtime_ns == written_ns
    assert (tmp_path / "paper" / "best.json").read_bytes() == committed
    report = json.loads((tmp_path / "evaluation.json").read_text())
    runs = report["sets"]["paper"]["runs"]
    assert runs and all(r["paper"]["episodes"] == 2 and r["paper"]["agent_errors"] == 0 for r in runs)
    assert sum(r["paper"]["successes"] for r in runs) >= 0.75 * 2 * len(runs)
    assert (tmp_path / "README.md").is_file()


def test_evaluate_ppo_writes_the_selection_into_out_and_the_committed_one_only_when_told(tmp_path):
    """In-process, no episodes: where ``scripts/evaluate_ppo.py`` writes each set's ``best.json``."""
    evaluate_ppo = load_script("evaluate_ppo", "evaluate_ppo")
    models, out = tmp_path / "models", tmp_path / "out"
    for seed, rate in ((0, 0.9), (1, 0.95)):
        (models / "paper" / f"seed{seed}").mkdir(parents=True)
        (models / "paper" / f"seed{seed}" / "best_model.zip").write_bytes(b"")
        (models / "paper" / f"seed{seed}" / "summary.json").write_text(
            json.dumps({"best_success_rate": rate, "best_mean_return": 1.0}))
    choice = evaluate_ppo.choose_best("paper", models)
    assert choice["seed"] == 1 and not (models / "paper" / "best.json").exists()  # choosing writes nothing

    committed_out = ROOT / "results" / "ppo"
    assert not evaluate_ppo.commits_selection(out, None)
    assert evaluate_ppo.commits_selection(committed_out, None)  # the committed evaluation
    assert evaluate_ppo.commits_selection(out, True)  # --write-selection
    assert not evaluate_ppo.commits_selection(committed_out, False)  # --no-write-selection

    written = evaluate_ppo.save_selection(choice, "paper", out, commit=False, models_dir=models)
    assert written == [out / "paper" / "best.json"] and not (models / "paper" / "best.json").exists()
    assert json.loads(written[0].read_text()) == choice
    written = evaluate_ppo.save_selection(choice, "paper", out, commit=True, models_dir=models)
    assert written[1] == models / "paper" / "best.json"
    assert json.loads(written[1].read_text())["seed"] == 1  # what load_agent("ppo:paper") reads
    from agents.ppo_agent import committed_run

    assert committed_run("paper", models_dir=models) == models / "paper" / "seed1"


# ---- training and sweeps -------------------------------------------------------------------------
def test_train_smoke_config(first_run, tmp_path):
    out = tmp_path / "run"
    done = run_script(first_run, "train.py", "configs/ppo/smoke.yaml", "--n-timesteps", 512, "--out", out,
                      "--no-progress")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] == 512 and 0.0 <= summary["success_rate"] <= 1.0
    assert (out / "best_model.zip").is_file() and (out / "best_vecnormalize.pkl").is_file()
    assert json.loads(done.stdout)["timesteps"] == 512


def test_sweep_smoke_config_and_its_report(first_run, tmp_path):
    config = yaml.safe_load((ROOT / "configs" / "sweeps" / "smoke.yaml").read_text())
    config.update(base=str(ROOT / "configs" / "ppo" / "smoke.yaml"), output_dir=str(tmp_path / "runs"),
                  n_trials=2, n_timesteps=1024, evaluation={"episodes": 3, "freq": 512})
    path = tmp_path / "smoke.yaml"
    path.write_text(yaml.safe_dump(config))
    done = run_script(first_run, "sweep.py", path, "--no-progress")
    assert "best trial" in done.stdout
    journal = tmp_path / "runs" / "smoke" / "optuna.journal"
    assert journal.is_file() and len(list((tmp_path / "runs" / "smoke").glob("trial_*/seed0"))) == 2
    report = tmp_path / "report"
    run_script(first_run, "sweep.py", "--report", "smoke", "--storage", journal, "--out", report)
    assert {"trials.csv", "best_config.yaml", "README.md"} <= {p.name for p in (report / "smoke").iterdir()}


# ---- system identification and the paper ------------------------------------------------------
def test_identify_synthetic_then_its_trials_file(first_run, tmp_path):
    synthetic = tmp_path / "synthetic"
    run_script(first_run, "identify.py", "--synthetic", "--true", "mu=0.36,e_theta=55,beta_deg=0.5",
               "--trials", 8, "--seed", 0, "--out", synthetic, "--no-progress")
    fit = json.loads((synthetic / "fit.json").read_text())
    assert fit["success"], fit["message"]
    assert abs(fit["errors"]["mu"]) < 0.05 and abs(fit["errors"]["beta_deg"]) < 0.5
    refit_dir = tmp_path / "refit"
    run_script(first_run, "identify.py", "--trials-file", synthetic / "trials.json", "--seed", 0,
               "--out", refit_dir, "--no-progress")
    refit = json.loads((refit_dir / "fit.json").read_text())
    assert refit["estimates"] == pytest.approx(fit["estimates"], rel=1e-6)  # same trials, same split
    assert (refit_dir / "trajectories.png").stat().st_size > 0


def test_reproduce_paper_smallest_run(first_run, tmp_path):
    run_script(first_run, "reproduce_paper.py", "--draws", 5, "--runs", 3, "--out", tmp_path)
    tables = json.loads((tmp_path / "tables.json").read_text())
    assert tables["draws"] == 5 and tables["fig10"]["nominal_success"]
    assert tables["fig10"]["noisy_runs"] == 3 and tables["fig10"]["noisy_successes"] >= 2
    for name in ("tables.md", "fig10_planning.png", "fig9_spread.png", "lipschitz.md", "corrections.md"):
        assert (tmp_path / name).stat().st_size > 0, name


# ---- the timing scripts, smallest options ------------------------------------------------------
def test_benchmark_push(first_run, tmp_path):
    out = tmp_path / "benchmark_push.json"
    run_script(first_run, "benchmark_push.py", "--pushes", 5, "--out", out)
    report = json.loads(out.read_text())
    assert set(report["scenarios"]) == {"one_point", "t2", "rotation"}
    assert all(s["modes"]["median_ms"] > 0 for s in report["scenarios"].values())
    assert out.with_suffix(".md").is_file()


def test_benchmark_ode(first_run, tmp_path):
    out = tmp_path / "benchmark_ode.json"
    run_script(first_run, "benchmark_ode.py", "--random", 4, "--per-kind", 2, "--contact-rich", 4,
               "--repeats", 1, "--out", out)
    report = json.loads(out.read_text())
    assert set(report["sets"]) == {"paper_primitives", "random", "contact_rich"}
    assert all(s["accuracy"]["pushes"] > 0 for s in report["sets"].values())


def test_benchmark_vector_formats(first_run):
    done = run_script(first_run, "benchmark_vector_formats.py", "--num-envs", 4, "--steps", 2, "--warmup", 1)
    rows = [line for line in done.stdout.splitlines() if line.startswith("| PegInHole")]
    assert len(rows) == 4
    # the default (no trajectories) takes the batched array step in every format
    assert all(row.split(" | ")[2].endswith("(True)") for row in rows), rows


@pytest.mark.expensive
def test_benchmark_env_smoke(first_run, tmp_path):
    # --smoke: about 20 s on a warm cache, but 130 s after the first test's compile alone
    # (what that test did not compile; 320 s on its own) on 2 loaded cores: still expensive
    out = tmp_path / "benchmark_env.json"
    run_script(first_run, "benchmark_env.py", "--smoke", "--out", out, timeout=EXPENSIVE_TIMEOUT_S)
    report = json.loads(out.read_text())
    assert report["args"]["smoke"] and report["args"]["ppo_rollout"] == 64
    assert report["single_env_steps_per_s"] > 0 and report["training_run"] is None
    rows = report["ppo_over_vector_envs"]
    assert {(r["vector_env"], r["ppo"]) for r in rows.values()} == {
        (env, ppo) for env in ("PegInHoleVecEnv (batched), 2 envs",
                               "PegInHoleVecEnv (batched, goal-frame codec: the training set-up), 2 envs",
                               "SubprocVecEnv, 2 envs")
        for ppo in ("sb3-default", "project")}
    assert all(r["frames"] == 64 and r["frames_per_s"] > 0 for r in rows.values())
    assert "Rollouts of 64 samples" in out.with_suffix(".md").read_text()


# ---- the redesign's safety net and the training-speed figures ---------------------------------
def test_safety_net_is_identical(first_run, tmp_path):
    """The outcomes the redesign must keep (scripts/safety_net.py) are those recorded."""
    done = run_script(first_run, "safety_net.py", "--check")
    assert "safety net: identical" in done.stdout


def test_training_speed_smallest_run(first_run, tmp_path):
    out = tmp_path / "speed"
    run_script(first_run, "training_speed.py", "--limit-configs", "configs/ppo/smoke.yaml", "--frames", 64,
               "--rounds", 1, "--config", "configs/ppo/smoke.yaml", "--seeds", 0, "--target", 0.01,
               "--out", out)
    doc = json.loads((out / "summary.json").read_text())
    run = doc["solve"]["runs"][0]
    assert run["evaluations"] and run["solved"] == (run["evaluations"][-1]["success_rate"] >= 0.01)
    assert doc["limit"][0]["share_of_limit"] > 0
    assert "## From scratch to" in (out / "README.md").read_text()
