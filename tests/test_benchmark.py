"""The benchmark: common seeds, statistics against scipy, resume, workers, errors, outputs."""

from __future__ import annotations

import csv
import gzip
import json
import math
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import binomtest
from script_module import load_script, usage_error

from agents.evaluation import runner
from agents.evaluation.episodes import (
    DEFAULT_ENV_ID,
    ENV_IDS,
    TEST_SET_NAMES,
    TIMING_FIELDS,
    HarnessError,
    make_env,
    run_episode,
)
from agents.evaluation.report import write_outputs
from agents.evaluation.runner import (
    _WORKER_AGENTS,
    Cell,
    agent_fingerprint,
    make_cells,
    prepare,
    run_cells,
    run_chunk,
    share_cores,
    stored_rows,
    threads_per_worker,
    warm_up,
    write_rows,
)
from agents.evaluation.statistics import (
    holm,
    mcnemar_exact,
    pairwise_mcnemar,
    seed_spread,
    summarize,
    train_test_matrix,
    wilson,
)
from agents.registry import load_agent, parse_spec

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "benchmark.py"
REQUIRED_CELL_KEYS = {"agent", "test_set", "init", "episodes", "seed_start", "successes", "rate", "ci95",
                      "mean_pushes", "jams", "fov_exits"}


@pytest.fixture(scope="module")
def script():
    """scripts/benchmark.py as a module."""
    return load_script("benchmark")


class Recorder:
    """Wraps an agent and keeps the first observation of each episode."""

    def __init__(self, agent):
        self.agent, self.first_obs = agent, []

    def reset(self, seed):
        if hasattr(self.agent, "reset"):
            self.agent.reset(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self.first_obs.append(np.array(obs))
        return self.agent.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


@pytest.mark.parametrize("init", ["paper", "wide"])
def test_common_seeds_are_common(init):
    planner, rand = Recorder(load_agent("planner:paper")), Recorder(load_agent("random"))
    env_a, env_b = make_env("2x", init), make_env("2x", init)  # as two workers would
    params_a, params_b = [], []
    for seed in (5, 6):
        for agent, env, params in ((planner, env_a, params_a), (rand, env_b, params_b)):
            row = run_episode(agent, env, seed, spec="x", test_set="2x", init=init)
            params.append(json.loads(row["params"]) | {k: row[k] for k in ("x0_um", "y0_um", "theta0_deg")})
    for o_a, o_b in zip(planner.first_obs, rand.first_obs, strict=True):
        np.testing.assert_array_equal(o_a, o_b)
    assert params_a == params_b
    # and they are draws: another seed gives another start and other parameters
    assert not np.array_equal(planner.first_obs[0], planner.first_obs[1])
    assert params_a[0]["mu"] != params_a[1]["mu"] and params_a[0]["x0_um"] != params_a[1]["x0_um"]
    # the row's parameters are the env's info["params"]
    _, info = env_a.reset(seed=6)
    assert {k: params_a[1][k] for k in info["params"]} == pytest.approx(info["params"], rel=1e-6)


@pytest.mark.parametrize("k, n", [(0, 10), (1, 10), (5, 10), (10, 10), (287, 300), (999, 1000), (3, 7)])
def test_wilson_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(method="wilson")
    np.testing.assert_allclose(wilson(k, n), (ci.low, ci.high), atol=1e-7)


@pytest.mark.parametrize("b, c", [(0, 1), (1, 0), (3, 0), (5, 9), (12, 12), (40, 17), (0, 25)])
def test_mcnemar_matches_scipy_and_the_binomial_sum(b, c):
    n = b + c
    exact = min(1.0, 2.0 * sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n)
    assert mcnemar_exact(b, c) == pytest.approx(binomtest(b, n, 0.5).pvalue, abs=1e-12)
    assert mcnemar_exact(b, c) == pytest.approx(exact, rel=1e-9)
    assert mcnemar_exact(0, 0) == 1.0


def _row(seed, success, pushes=2, jams=0, outcome=None, agent="a"):
    return {"agent": agent, "seed": seed, "success": int(success), "pushes": pushes,
            "elapsed_s": 10.0 * pushes, "jams": jams,
            "outcome": outcome or ("success" if success else "out_of_pushes"),
            "position_error_um": 10.0, "angle_error_deg": 1.0, "decision_ms": "1.0;3.0",
            "episode_s": 0.5, "episode_cpu_s": 0.4}


def test_summary_and_pairs_on_known_rows():
    cell_a = Cell("planner:paper", "paper", "wide", 5, 10)
    cell_b = Cell("random", "paper", "wide", 5, 10)
    rows_a = [_row(10, 1, 2), _row(11, 1, 4), _row(12, 0, jams=2), _row(13, 1, 3),
              _row(14, 0, outcome="fov_exit")]
    rows_b = [_row(10, 0), _row(11, 1, 2), _row(12, 1, 2), _row(13, 0, jams=1), _row(14, 0)]
    s = summarize(cell_a, rows_a)
    assert REQUIRED_CELL_KEYS <= set(s)
    assert (s["episodes"], s["seed_start"], s["successes"], s["rate"]) == (5, 10, 3, 0.6)
    assert s["ci95"] == list(wilson(3, 5))
    assert s["mean_pushes"] == 3.0 and s["median_pushes"] == 3.0     # of the successes
    assert (s["jams"], s["jammed_episodes"], s["fov_exits"], s["out_of_pushes"]) == (2, 1, 1, 1)
    assert s["decisions"] == 10 and s["decision_ms"]["median"] == 2.0
    (t,) = pairwise_mcnemar({cell_a: rows_a, cell_b: rows_b})
    assert (t["a"], t["b"], t["pairs"], t["both"], t["a_only"], t["b_only"], t["neither"]) == (
        "planner:paper", "random", 5, 1, 2, 1, 1)
    assert t["p_value"] == pytest.approx(binomtest(2, 3, 0.5).pvalue)
    matrix = train_test_matrix([s, summarize(cell_b, rows_b)], "planner")
    assert matrix == {"wide": {"planner:paper": {"paper": {"rate": 0.6, "ci95": s["ci95"], "episodes": 5}}}}


def test_ppo_matrix_and_seed_spread():
    def cell(agent, test_set, k, n=10):
        return {"agent": agent, "test_set": test_set, "init": "paper", "rate": k / n,
                "ci95": list(wilson(k, n)), "episodes": n}

    summary = [cell("ppo:paper:seed0", "paper", 2), cell("ppo:paper:seed1", "paper", 6),
               cell("ppo:paper:seed2", "paper", 5), cell("ppo:2x:seed0", "paper", 1),
               cell("ppo:paper:seed0", "2x", 1)]
    (g,) = seed_spread(summary)          # only groups of two seeds or more
    assert (g["train_set"], g["test_set"], g["seeds"]) == ("paper", "paper", [0, 1, 2])
    assert (g["rates"], g["median"], g["min"], g["max"]) == ([0.2, 0.6, 0.5], 0.5, 0.2, 0.6)
    # per-seed rows while no selected-seed agent ran, the selected seeds alone once one did
    assert set(train_test_matrix(summary, "ppo")["paper"]) == {"ppo:paper:seed0", "ppo:paper:seed1",
                                                               "ppo:paper:seed2", "ppo:2x:seed0"}
    matrix = train_test_matrix([*summary, cell("ppo:paper", "paper", 6)], "ppo")
    assert matrix == {"paper": {"ppo:paper": {"paper": {"rate": 0.6, "ci95": list(wilson(6, 10)),
                                                        "episodes": 10}}}}


def test_agent_exceptions_are_failed_episodes_with_their_traceback():
    class Fails:
        calls = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.calls += 1
            if self.calls == 2:
                raise ZeroDivisionError("planner divided by zero")
            return load_agent("random").predict(obs)

    class BadAction:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            action = {"speed": 0, "dtp_height_um": np.nan, "push_um": 10.0, "stp": 0, "stp_height_um": 0.0}
            return action, None

    env = make_env("paper", "paper")
    row = run_episode(Fails(), env, 0)
    assert (row["outcome"], row["success"], row["decisions"]) == ("agent_error", 0, 2)
    assert "Traceback" in row["error"] and "ZeroDivisionError: planner divided by zero" in row["error"]
    assert row["pushes"] == 1
    row = run_episode(BadAction(), env, 0)
    assert row["outcome"] == "agent_error" and "outside the action space" in row["error"]
    assert "'dtp_height_um': nan" in row["error"] and row["pushes"] == 0


class _EnvBreaksAt(gym.Wrapper):
    """An env whose ``step`` raises on a valid action from seed ``bad_seed`` on: a bug of the
    env, not of the agent."""

    def __init__(self, env, bad_seed):
        super().__init__(env)
        self.bad_seed, self.seed = bad_seed, None

    def reset(self, *, seed=None, options=None):
        self.seed = seed
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        if self.seed is not None and self.seed >= self.bad_seed:
            raise RuntimeError("the env broke")
        return self.env.step(action)


def test_an_env_failure_stops_the_run_and_keeps_the_stored_cells(tmp_path, monkeypatch):
    env = _EnvBreaksAt(make_env("paper", "paper"), bad_seed=5)
    with pytest.raises(HarnessError, match=r"env.step failed on a valid action of 'random' in "
                       r"paper/paper, seed 5: RuntimeError\('the env broke'\)") as caught:
        run_episode(load_agent("random"), env, 5, spec="random", test_set="paper", init="paper")
    assert isinstance(caught.value.__cause__, RuntimeError)

    real_make_env = runner.make_env
    monkeypatch.setattr(runner, "make_env", lambda t, i, e: _EnvBreaksAt(real_make_env(t, i, e), 5)
                        if i == "wide" else real_make_env(t, i, e))
    monkeypatch.setattr(runner, "_WORKER_ENVS", {})
    cells = make_cells(["random"], ["paper"], ["paper", "wide"], 3, 3)
    with pytest.raises(HarnessError, match="wide"):
        run_cells(cells, tmp_path, progress=False, chunk_size=1)
    assert [p.name for p in tmp_path.iterdir()] == [cells[0].filename]  # the complete cell only
    assert stored_rows(cells[0], tmp_path) is not None


def test_warm_up_does_not_swallow_errors(monkeypatch):
    class Broken:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            raise ImportError("no such model")

    env = make_env("paper", "paper")
    with pytest.raises(ImportError, match="no such model"):
        warm_up(Broken(), env)
    monkeypatch.setattr(runner, "load_agent", lambda spec: Broken())
    monkeypatch.setattr(runner, "_WORKER_AGENTS", {})
    with pytest.raises(HarnessError, match="cell broken / paper / paper: loading the agent, making "
                       "the env or warming them up failed"):
        prepare(Cell("broken", "paper", "paper", 1, 0))
    assert "broken" not in _WORKER_AGENTS  # a later try loads it again


def test_a_cell_where_every_episode_errored_is_an_error_not_a_rate(tmp_path, monkeypatch, script, capsys):
    class FailsAfterWarmUp:
        calls = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.calls += 1
            if self.calls > 1:
                raise RuntimeError("agent broke")
            return load_agent("random").predict(obs)

    real_load = runner.load_agent
    monkeypatch.setattr(runner, "load_agent", lambda spec: FailsAfterWarmUp() if spec == "nominal-planner"
                        else real_load(spec))
    monkeypatch.setattr(runner, "_WORKER_AGENTS", {})
    out = tmp_path / "bench"
    rc = script.main(["--agents", "nominal-planner,random", "--episodes", "3", "--init", "paper",
                      "--workers", "1", "--no-plots", "--out", str(out)])
    assert rc == 1
    printed = capsys.readouterr()
    assert "error: 1 cell(s) measured nothing" in printed.err
    assert "nominal-planner on paper/paper" in printed.err
    assert "| nominal-planner | paper | paper | 3 | 0 | **error** |" in printed.out
    doc = json.loads((out / "summary.json").read_text())
    bad, good = doc["cells"]
    assert (bad["status"], bad["rate"], bad["ci95"], bad["agent_errors"]) == ("error", None, None, 3)
    assert (good["status"], good["agent"]) == ("ok", "random") and good["rate"] is not None
    assert doc["mcnemar"] == []  # an errored cell takes part in no paired test
    assert "measured nothing" in (out / "report.md").read_text()


def test_paired_tests_cover_every_pair_of_agents():
    rows = {
        "random": [_row(s, int(s < 2), 2, agent="random") for s in range(6)],
        "nominal-planner": [_row(s, int(s < 5), 2, agent="nominal-planner") for s in range(6)],
        "ppo:paper": [_row(s, int(s % 2 == 0), 2, agent="ppo:paper") for s in range(6)],
    }
    results = {Cell(a, "paper", "paper", 6, 0): r for a, r in rows.items()}
    tests = {(t["a"], t["b"]): t for t in pairwise_mcnemar(results)}
    assert set(tests) == {("ppo:paper", "nominal-planner"), ("ppo:paper", "random"),
                          ("nominal-planner", "random")}
    t = tests[("nominal-planner", "random")]
    assert (t["pairs"], t["both"], t["a_only"], t["b_only"], t["neither"]) == (6, 2, 3, 0, 1)
    assert t["p_value"] == pytest.approx(binomtest(3, 3, 0.5).pvalue)


@pytest.mark.parametrize("argv, message", [
    (["--episodes", "0"], "episodes must be >= 1, got 0"),
    (["--agents", ","], "--agents ',' names no agent"),
    (["--agents", " "], "names no agent"),
])
def test_script_rejects_empty_runs(script, argv, message, capsys, tmp_path):
    assert message in usage_error(script, [*argv, "--out", str(tmp_path / "out")], capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kwargs, message", [
    ({"test_sets": ["paper", "5x"]}, "unknown test set '5x'; valid are nominal, paper, 2x, 4x"),
    ({"inits": ["narrow"]}, "unknown init 'narrow'; valid are paper, wide"),
    ({"agents": ["planner:paper", "ppo"]}, "bad agent spec 'ppo'"),
    ({"episodes": 0}, "episodes must be >= 1"),
    ({"test_sets": []}, "no test set given"),
])
def test_bad_cells_are_clear_errors(kwargs, message):
    args = {"agents": ["random"], "test_sets": ["paper"], "inits": ["paper"], "episodes": 3, "seed_start": 0}
    with pytest.raises(ValueError, match=message):
        make_cells(**(args | kwargs))


def _grid():
    return make_cells(["random", "planner:paper"], ["nominal", "paper"], ["paper"], 4, 20)


def _outputs(out, results):
    doc = write_outputs(out, results, {"command": "test", "wall_s": 0.0, "workers": 1}, plots=False)
    for cell in doc["cells"]:
        for key in TIMING_FIELDS:
            cell.pop(key)
    with open(out / "episodes.csv", newline="") as f:
        episodes = [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in csv.DictReader(f)]
    return doc, episodes


def test_a_resumed_run_equals_a_fresh_one(tmp_path, monkeypatch):
    cells = _grid()
    fresh = run_cells(cells, tmp_path / "fresh" / "cells", progress=False)

    real_chunk, calls = run_chunk, []

    def interrupted(cell, seeds):
        if (cell.agent, cell.test_set) == ("planner:paper", "nominal"):
            raise KeyboardInterrupt
        calls.append((cell.agent, cell.test_set))
        return real_chunk(cell, seeds)

    monkeypatch.setattr(runner, "run_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_cells(cells, tmp_path / "resumed" / "cells", progress=False, chunk_size=2)
    stored = sorted(p.name for p in (tmp_path / "resumed" / "cells").iterdir())
    assert stored == sorted(c.filename for c in cells if c.agent == "random")  # complete cells only

    calls.clear()
    monkeypatch.setattr(runner, "run_chunk", lambda cell, seeds: (calls.append((cell.agent, cell.test_set)),
                                                             real_chunk(cell, seeds))[1])
    resumed = run_cells(cells, tmp_path / "resumed" / "cells", progress=False, log=lambda m: None)
    assert set(calls) == {("planner:paper", "nominal"), ("planner:paper", "paper")}   # stored cells skipped
    assert list(resumed) == cells
    for cell in cells:
        assert _without_timing(resumed[cell]) == _without_timing(fresh[cell])
    assert _outputs(tmp_path / "fresh", fresh) == _outputs(tmp_path / "resumed", resumed)


def test_workers_give_the_rows_of_a_serial_run(tmp_path):
    cells = make_cells(["random"], ["paper"], ["paper", "wide"], 6, 3)
    serial = run_cells(cells, tmp_path / "serial", progress=False)
    parallel = run_cells(cells, tmp_path / "parallel", workers=2, chunk_size=2, progress=False)
    for cell in cells:
        assert [r["seed"] for r in parallel[cell]] == list(cell.seeds)
        assert _without_timing(parallel[cell]) == _without_timing(serial[cell])


def test_a_cell_file_with_other_seeds_runs_again(tmp_path):
    (cell,) = make_cells(["random"], ["paper"], ["paper"], 3, 0)
    rows = run_cells([cell], tmp_path, progress=False)[cell]
    write_rows(tmp_path / cell.filename, rows[:2])       # a damaged file
    assert stored_rows(cell, tmp_path) is None
    again = run_cells([cell], tmp_path, progress=False)[cell]
    assert _without_timing(again) == _without_timing(rows)


def test_script_writes_the_outputs(script, tmp_path, capsys):
    out = tmp_path / "bench"
    assert script.main(["--agents", "planner:paper,random", "--episodes", "3", "--init", "paper",
                                   "--workers", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| planner:paper | paper | paper | 3 |" in printed
    doc = json.loads((out / "summary.json").read_text())
    assert doc["command"].endswith("scripts/benchmark.py --agents planner:paper,random --episodes 3 "
                                   f"--init paper --workers 1 --out {out}")
    assert [(c["agent"], c["init"]) for c in doc["cells"]] == [("planner:paper", "paper"),
                                                               ("random", "paper")]
    assert all(REQUIRED_CELL_KEYS <= set(c) for c in doc["cells"])
    assert {p.name for p in out.iterdir()} >= {"summary.json", "episodes.csv", "report.md", "rates.png",
                                               "train_test.png", "final_errors.png", "cells"}
    assert "exact McNemar" in (out / "report.md").read_text()
    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    # a rerun reads the stored cells back; here it writes the episodes gzip-compressed
    assert script.main(["--agents", "planner:paper,random", "--episodes", "3", "--init", "paper",
                        "--workers", "1", "--out", str(out), "--gzip-episodes", "--no-plots"]) == 0
    assert "2 of 2 cells already stored" in capsys.readouterr().err
    assert not (out / "episodes.csv").exists()
    with gzip.open(out / "episodes.csv.gz", "rt", newline="") as f:
        assert list(csv.DictReader(f)) == rows


@pytest.mark.parametrize("argv, message", [
    (["--test-sets", "paper,8x"], "unknown test set '8x'"),
    (["--init", "far"], "unknown init 'far'"),
    (["--agents", "planner:3x"], "bad agent spec 'planner:3x'"),
])
def test_script_rejects_bad_names(script, argv, message, capsys, tmp_path):
    assert message in usage_error(script, [*argv, "--out", str(tmp_path)], capsys)


def test_script_explicit_ppo_without_a_model_is_an_error(script, capsys, tmp_path):
    assert script.main(["--agents", "ppo:paper:seed987654", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "error: agent 'ppo:paper:seed987654'" in err
    assert not (tmp_path / "summary.json").exists()


def test_cells_are_keyed_by_the_agents_fingerprint(tmp_path, monkeypatch):
    # a stored cell made by other agent code is not resumed: its file name differs
    (cell,) = make_cells(["planner:paper"], ["paper"], ["wide"], 3, 0)
    assert cell.fingerprint == agent_fingerprint("planner:paper") and cell.fingerprint in cell.filename
    assert agent_fingerprint("random") != cell.fingerprint
    source = tmp_path / "planner_source.py"
    source.write_text("x = 1\n")
    monkeypatch.setattr(runner, "_ROOT", tmp_path)
    monkeypatch.setattr(runner, "_ENV_SOURCES", ())
    monkeypatch.setattr(runner, "_PLANNER_SOURCES", ("planner_source.py",))
    before = agent_fingerprint("planner:paper")
    source.write_text("x = 2\n")
    assert agent_fingerprint("planner:paper") != before
    cells_dir = tmp_path / "cells"
    old = Cell("planner:paper", "paper", "wide", 3, 0, before)
    write_rows(cells_dir / old.filename, [_row(s, 1, 2, agent="planner:paper") for s in range(3)])
    new = Cell("planner:paper", "paper", "wide", 3, 0, agent_fingerprint("planner:paper"))
    assert (cells_dir / old.filename).exists() and new.filename != old.filename
    assert stored_rows(new, cells_dir) is None


def test_pymunk_test_sets_run_the_same_episodes_on_the_second_engine():
    """``paper@pymunk``: a valid test set whose env runs on pymunk, with the draws of
    ``paper`` on common seeds (the same first observation and parameters)."""
    from agents.evaluation.episodes import check_test_sets, make_env, split_test_set

    assert check_test_sets(["paper", "4x@pymunk"]) == ["paper", "4x@pymunk"]
    assert split_test_set("4x@pymunk") == ("4x", "pymunk") and split_test_set("2x") == ("2x", "quasi-static")
    with pytest.raises(ValueError, match="unknown test set 'paper@bullet'"):
        check_test_sets(["paper@bullet"])
    qs, pm = make_env("paper", "wide"), make_env("paper@pymunk", "wide")
    assert pm.unwrapped.config.backend == "pymunk" and qs.unwrapped.config.backend == "quasi-static"
    oa, ia = qs.reset(seed=11)
    ob, ib = pm.reset(seed=11)
    assert np.array_equal(oa, ob) and ia["params"] == ib["params"]


def test_share_cores_gives_each_worker_its_share_of_numba_threads(monkeypatch):
    import numba

    monkeypatch.setattr(runner.os, "cpu_count", lambda: 2)
    before = numba.get_num_threads()
    try:
        assert share_cores(2) == 1 and numba.get_num_threads() == 1
        assert threads_per_worker(2) == 1
        assert threads_per_worker(1) == min(2, numba.config.NUMBA_NUM_THREADS)
        assert share_cores(5) == 1
        expect = min(2, numba.config.NUMBA_NUM_THREADS)
        assert share_cores(1) == expect and numba.get_num_threads() == expect
    finally:
        numba.set_num_threads(before)


# ---- the script as a user runs it: worker failures and signals ------------------------------
REPO = SCRIPT.parent.parent

_BREAK_ENV = '''
import os
if os.environ.get("BREAK_ENV_AT_SEED"):
    import meso_gym.envs.peg_in_hole as _m
    _bad, _reset = int(os.environ["BREAK_ENV_AT_SEED"]), _m.PegInHoleEnv.reset
    def _broken_reset(self, *, seed=None, options=None):
        if seed == _bad:
            raise RuntimeError("injected env failure")
        return _reset(self, seed=seed, options=options)
    _m.PegInHoleEnv.reset = _broken_reset
'''


def _run_script(args, env=None, **kwargs):
    import subprocess
    import sys

    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=REPO, capture_output=True, text=True,
                          timeout=600, env=env, **kwargs)


def test_a_worker_harness_failure_stops_the_run_loudly_and_resumes(tmp_path):
    """An env failure inside a worker process (injected by a ``sitecustomize`` that every
    process of the run imports) stops the run with exit 1, the cell and the worker's
    traceback, writing no report; the cell stored before stays valid and a rerun goes on
    from it."""
    (tmp_path / "inject").mkdir()
    (tmp_path / "inject" / "sitecustomize.py").write_text(_BREAK_ENV)
    out = tmp_path / "bench"
    base = ["--agents", "random", "--test-sets", "paper", "--episodes", "6", "--seed-start", "1000",
            "--workers", "2", "--chunk-size", "2", "--no-plots", "--out", str(out)]
    first = _run_script([*base, "--init", "wide"])
    assert first.returncode == 0, first.stderr[-3000:]
    report = (out / "report.md").read_text()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "inject"), "BREAK_ENV_AT_SEED": "1003"}
    broken = _run_script([*base, "--init", "wide,paper"], env=env)
    assert broken.returncode == 1, broken.stderr[-3000:]
    assert "1 of 2 cells already stored" in broken.stderr
    assert "error: env.reset failed in paper/paper, seed 1003: RuntimeError('injected env failure')" \
        in broken.stderr
    assert "_broken_reset" in broken.stderr  # the worker's own traceback
    assert "1 of 2 cells are stored" in broken.stderr and (out / "report.md").read_text() == report
    again = _run_script([*base, "--init", "wide,paper"])
    assert again.returncode == 0, again.stderr[-3000:]
    assert "1 of 2 cells already stored" in again.stderr
    doc = json.loads((out / "summary.json").read_text())
    assert [(c["init"], c["episodes"], c["agent_errors"]) for c in doc["cells"]] == [("wide", 6, 0),
                                                                                     ("paper", 6, 0)]


def _children(pid):
    import subprocess

    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in found]


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("signame, ignore_sigint", [("SIGTERM", False), ("SIGINT", True)])
def test_a_signal_stops_the_run_and_its_workers(tmp_path, signame, ignore_sigint):
    """SIGTERM, and SIGINT in a run that inherited it ignored (``cmd &`` in a script), stop
    the run as Ctrl-C does: exit 130, the workers and the resource tracker gone, the
    stored cells kept."""
    import signal
    import subprocess
    import sys
    import time

    def preexec():
        if ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    out = tmp_path / "bench"
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--agents", "planner:paper", "--test-sets",
                             "paper", "--init", "wide", "--episodes", "2000", "--workers", "2",
                             "--no-plots", "--out", str(out)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=preexec, start_new_session=True)
    try:
        deadline, workers = time.monotonic() + 300, []
        while time.monotonic() < deadline and proc.poll() is None:
            workers = [p for p in _children(proc.pid)
                       if "multiprocessing" in open(f"/proc/{p}/cmdline").read()]
            if len([p for p in workers if "spawn_main" in open(f"/proc/{p}/cmdline").read()]) >= 2:
                break
            time.sleep(0.5)
        assert proc.poll() is None and len(workers) >= 3, "the workers did not start"  # 2 + the tracker
        time.sleep(3.0)
        proc.send_signal(getattr(signal, signame))
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err[-3000:]
        assert "interrupted: 0 of 1 cells are stored" in err
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(map(_alive, workers)), "a worker or the resource tracker outlived the run"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _holm_rejections(p_values, alpha):
    """Holm's step-down procedure as defined: sort, reject while ``p_(k) ≤ α / (m − k + 1)``."""
    m, rejected = len(p_values), set()
    for k, i in enumerate(sorted(range(m), key=lambda i: p_values[i]), start=1):
        if p_values[i] > alpha / (m - k + 1):
            break
        rejected.add(i)
    return rejected


@pytest.mark.parametrize("seed", range(5))
def test_holm_adjusted_p_values_reject_what_holms_procedure_rejects(seed):
    rng = np.random.default_rng(seed)
    p = list(rng.uniform(0, 0.2, size=int(rng.integers(1, 12))) ** 2)
    adjusted = holm(p)
    assert all(a >= q for a, q in zip(adjusted, p, strict=True)) and max(adjusted) <= 1.0
    for alpha in np.linspace(0.001, 0.2, 60):
        assert {i for i, a in enumerate(adjusted) if a <= alpha} == _holm_rejections(p, alpha)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])  # worked by hand


def test_the_paired_tests_carry_their_holm_adjusted_p_values():
    rows = {a: [_row(s, int(s < k), 2, agent=a) for s in range(20)]
            for a, k in (("planner:paper", 19), ("nominal-planner", 8), ("random", 1))}
    tests = pairwise_mcnemar({Cell(a, "paper", "paper", 20, 0): r for a, r in rows.items()})
    assert [t["p_holm"] for t in tests] == pytest.approx(holm([t["p_value"] for t in tests]))


def test_a_jam_ends_a_v2_episode_as_its_own_outcome_and_v1_cells_are_apart():
    v2 = make_env("paper", "wide")
    assert v2.spec.id == ENV_IDS["v2"] == DEFAULT_ENV_ID
    agent = load_agent("random")
    rows = [run_episode(agent, v2, s, spec="random", test_set="paper", init="wide") for s in range(6)]
    jammed = [r for r in rows if r["outcome"] == "jammed"]
    assert jammed, "random pushes jam often; none did in 6 episodes"
    assert all(r["jams"] == 1 and r["success"] == 0 for r in jammed)
    summary = summarize(Cell("random", "paper", "wide", 6, 0), rows)
    assert summary["jam_failures"] == len(jammed)
    v1 = make_env("paper", "wide", ENV_IDS["v1"])
    row = run_episode(agent, v1, jammed[0]["seed"], spec="random", test_set="paper", init="wide")
    assert row["outcome"] != "jammed"  # v1: a jam costs only its time
    (c1,), (c2,) = (make_cells(["random"], ["paper"], ["wide"], 3, 0, ENV_IDS[v]) for v in ("v1", "v2"))
    assert c1.filename != c2.filename and "__v1__" in c1.filename and "__v2__" in c2.filename
    with pytest.raises(ValueError, match="unknown env 'meso_gym/PegInHole-v9'"):
        make_cells(["random"], ["paper"], ["wide"], 3, 0, "meso_gym/PegInHole-v9")


def test_the_full_v2_run_plays_each_training_seed_on_its_own_set(script, monkeypatch, tmp_path):
    seen = {}

    def run_cells(cells, cells_dir, **kwargs):
        seen["cells"], seen["dir"] = cells, cells_dir
        return 130  # stop before any episode, as an interrupt would

    monkeypatch.setattr(script, "run_cells_for_script", run_cells)
    assert script.main(["--full"]) == 130
    assert seen["dir"] == Path("results/benchmark_full_v2/cells")
    by_agent: dict[str, set] = {}
    for cell in seen["cells"]:
        by_agent.setdefault(cell.agent, set()).add((cell.test_set, cell.init))
        assert (cell.episodes, cell.env_id) == (1000, ENV_IDS["v2"])
    every = {(t, i) for t in TEST_SET_NAMES if "@" not in t for i in ("paper", "wide")}
    seeds = [a for a in by_agent if parse_spec(a)[2] is not None]
    assert seeds and {parse_spec(a)[0] for a in seeds} <= {"ppo-v2", "hybrid"}
    for agent, where in by_agent.items():
        kind, trained_on, seed = parse_spec(agent)
        assert where == ({(trained_on, "paper"), (trained_on, "wide")} if seed is not None else every), agent
    assert {"planner:4x", "margin-planner:4x", "ppo-v2:paper", "ppo:paper", "random"} <= set(by_agent)


def test_training_seeds_take_part_in_no_paired_test():
    rows = {a: [_row(s, int(s < k), 2, agent=a) for s in range(6)]
            for a, k in (("planner:paper", 6), ("ppo-v2:paper", 3), ("ppo-v2:paper:seed1", 1))}
    tests = pairwise_mcnemar({Cell(a, "paper", "paper", 6, 0): r for a, r in rows.items()})
    assert [(t["a"], t["b"]) for t in tests] == [("planner:paper", "ppo-v2:paper")]


def test_committed_ppo_names_each_kind_and_its_seeds(script):
    from agents.ppo_agent import MODELS_DIR_V2, committed_seeds

    found, notes = script.committed_ppo(["paper"], every_seed=True, kind="ppo-v2")
    seeds = committed_seeds("paper", MODELS_DIR_V2)
    assert found == ["ppo-v2:paper"] + [f"ppo-v2:paper:seed{k}" for k in seeds]
    assert notes == []
    assert script.DEFAULT_AGENTS[:4] == ("planner:paper", "hybrid:paper", "ppo-v2:paper", "ppo:paper")


def test_a_stop_that_a_finalizer_swallowed_still_stops_the_run(tmp_path, monkeypatch):
    """A Ctrl-C whose handler ran inside a ``__del__`` (Python drops the exception there)
    stops the run after the chunk it landed in; nothing of the unfinished cell is stored."""
    import signal
    import sys
    import time

    from agents.signals import stop_run

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, inside the finalizer

    chunks = []
    run_chunk = runner.run_chunk

    def run_chunk_with_a_finalizer(cell, seeds):
        chunks.append(seeds)
        if len(chunks) == 1:
            Finalized()  # dropped at once: its KeyboardInterrupt goes nowhere
        return run_chunk(cell, seeds)

    monkeypatch.setattr(runner, "run_chunk", run_chunk_with_a_finalizer)
    dropped = []
    monkeypatch.setattr(sys, "unraisablehook", lambda unraisable: dropped.append(unraisable.exc_type))
    cells = make_cells(["random"], ["paper"], ["paper"], 4, 0, ENV_IDS["v2"])
    previous = signal.signal(signal.SIGINT, stop_run)
    try:
        with pytest.raises(KeyboardInterrupt):
            runner.run_cells(cells, tmp_path / "cells", chunk_size=2, progress=False, log=lambda m: None)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert dropped == [KeyboardInterrupt] and len(chunks) == 1  # stopped after the first chunk
    assert not list((tmp_path / "cells").glob("*.csv"))
    # the request does not outlive the run: the next one in this process completes
    assert len(runner.run_cells(cells, tmp_path / "cells", progress=False, log=lambda m: None)[cells[0]]) == 4
