"""The robustness sweep: pinned values, design ranges, outputs, resume, and the benchmark's rows."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from script_module import load_script, usage_error

import agents.evaluation.robustness as rb
from agents.evaluation import runner
from agents.evaluation.episodes import TIMING_FIELDS, HarnessError, run_episode
from agents.evaluation.runner import Cell, read_cell, run_chunk, write_rows
from agents.evaluation.statistics import wilson
from agents.registry import load_agent
from meso_gym.envs import ENV_ID_V1, ENV_ID_V2
from meso_gym.uncertainty import load_uncertainty_set

REQUIRED_CELL_KEYS = {"agent", "parameter", "value", "in_range", "episodes", "successes",
                      "jam_free_successes", "ci95"}


@pytest.fixture(scope="module")
def script():
    """scripts/robustness.py as a module."""
    return load_script("robustness")


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


def _paper_env(init="paper"):
    return gym.make(ENV_ID_V2, uncertainty="paper", init=init, record_trajectory=False)


@pytest.mark.parametrize("parameter, value, pinned", [
    ("mu", 0.45, {"mu": 0.45}), ("mu", 0.2, {"mu": 0.2}), ("beta_deg", 1.2, {"beta_deg": 1.2}),
    ("beta_deg", -0.5, {"beta_deg": -0.5}),
    ("e_ratio", 1.25, {"e_x": 160.89, "e_theta": 1.25 * 60.64}),
])
def test_a_pinned_parameter_is_the_episodes_true_one_and_the_rest_is_drawn_as_in_paper(parameter, value,
                                                                                       pinned):
    env, paper = rb.make_sweep_env(parameter, value), _paper_env()
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        obs_paper, info_paper = paper.reset(seed=seed)
        for key, expected in pinned.items():
            assert info["params"][key] == pytest.approx(expected, rel=1e-12)
        # everything else as the paper set draws it, from the same generator calls
        assert {k: v for k, v in info["params"].items() if k not in pinned} == \
            {k: v for k, v in info_paper["params"].items() if k not in pinned}
        np.testing.assert_array_equal(obs, obs_paper)
        np.testing.assert_array_equal(info["true_pose"], info_paper["true_pose"])
    row = run_episode(load_agent("random"), env, 3)
    for key, expected in pinned.items():
        assert json.loads(row["params"])[key] == pytest.approx(expected, rel=1e-6)
    if parameter == "e_ratio":
        p = info["params"]
        assert p["e_theta"] / p["e_x"] == pytest.approx(value * 60.64 / 160.89, rel=1e-12)


def test_the_bounds_and_the_scale_are_the_envs_set():
    paper = load_uncertainty_set("paper")
    unc = rb.make_sweep_env("sensing", 3.0).unwrapped.uncertainty
    assert (unc.sensing_position_um, unc.sensing_angle_rad) == pytest.approx((15.0, math.radians(0.9)))
    assert (unc.actuation_um, unc.param_bounds) == (paper.actuation_um, paper.param_bounds)
    unc = rb.make_sweep_env("placement", 6.0).unwrapped.uncertainty
    assert unc.actuation_um == 30.0 and unc.sensing_position_um == paper.sensing_position_um
    assert rb.make_sweep_env("scale", 1.0).unwrapped.uncertainty == paper  # the benchmark's paper cell
    two, twox = rb.make_sweep_env("scale", 2.0).unwrapped.uncertainty, load_uncertainty_set("2x")
    for key, (low, high) in twox.param_bounds.items():
        assert two.param_bounds[key] == pytest.approx((low, high), rel=1e-12)
    assert two.sensing_position_um == twox.sensing_position_um
    zero = rb.make_sweep_env("scale", 0.0).unwrapped.uncertainty
    assert zero.sensing_position_um == zero.actuation_um == zero.stop_latency_s == 0.0
    assert all(low == high for low, high in zero.param_bounds.values())


def test_in_range_at_the_boundaries():
    r0 = 60.64 / 160.89
    ratio_low, ratio_high = 57.608 / 168.9345 / r0, 63.672 / 152.8455 / r0
    cases = [("mu", 0.30, True), ("mu", 0.36, True), ("mu", 0.33, True), ("mu", 0.2999, False),
             ("mu", 0.3601, False), ("beta_deg", 0.0, True), ("beta_deg", 0.4, True),
             ("beta_deg", -0.001, False), ("beta_deg", 0.401, False),
             ("e_ratio", ratio_low, True), ("e_ratio", ratio_high, True), ("e_ratio", 1.0, True),
             ("e_ratio", ratio_low * 0.999, False), ("e_ratio", ratio_high * 1.001, False),
             ("sensing", 0.0, True), ("sensing", 1.0, True), ("sensing", 1.001, False),
             ("placement", 1.0, True), ("placement", 1.001, False),
             ("scale", 0.0, True), ("scale", 1.0, True), ("scale", 1.001, False)]
    for spec in ("planner:paper", "margin-planner", "ppo:paper:seed0"):
        for parameter, value, expected in cases:
            assert rb.in_range(spec, parameter, value) is expected, (spec, parameter, value)
    assert rb.in_range("ppo:2x:seed1", "scale", 2.0) and not rb.in_range("ppo:2x:seed1", "scale", 2.001)
    assert rb.in_range("planner:4x", "mu", 0.45) and not rb.in_range("planner:4x", "mu", 0.4501)
    assert rb.in_range("planner:2x", "beta_deg", -0.2) and rb.in_range("planner:2x", "sensing", 2.0)
    assert rb.in_range("nominal-planner", "mu", 0.33) and not rb.in_range("nominal-planner", "mu", 0.3301)
    assert rb.in_range("nominal-planner", "scale", 0.0) and not rb.in_range("nominal-planner", "scale", 0.1)
    assert rb.in_range("random", "mu", 0.33) is None


def test_bad_values_and_names_are_clear_errors():
    with pytest.raises(ValueError, match="unknown parameter 'friction'"):
        rb.make_sweep_cells(["random"], {"friction": [0.3]}, "paper", 2, 0)
    with pytest.raises(ValueError, match="mu: a value must be >= 0"):
        rb.make_sweep_cells(["random"], {"mu": [0.3, -0.1]}, "paper", 2, 0)
    with pytest.raises(ValueError, match="unknown engine"):
        rb.make_sweep_cells(["random"], {"mu": [0.3]}, "paper", 2, 0, engine="bullet")
    with pytest.raises(ValueError, match="bad agent spec"):
        rb.make_sweep_cells(["planner:5x"], {"mu": [0.3]}, "paper", 2, 0)


def test_the_rows_are_the_benchmarks_on_an_equivalently_built_env(tmp_path):
    """A cell's rows are :func:`agents.evaluation.episodes.run_episode`'s on the paper env with the
    parameter set at each reset; ``scale = 1`` rows are the benchmark's ``paper`` cell's."""
    seeds = range(7, 10)
    cells = rb.make_sweep_cells(["random", "margin-planner"], {"mu": [0.45], "scale": [1.0]}, "paper",
                                len(seeds), seeds[0])
    results = rb.run_sweep(cells, tmp_path / "cells", progress=False, log=lambda m: None)
    for cell in cells:
        agent = load_agent(cell.agent)
        if cell.parameter == "mu":
            env = _paper_env()
            expected = []
            for s in seeds:
                env_pinned = rb.PinParams(env, {"mu": 0.45})
                expected.append(run_episode(agent, env_pinned, s, spec=cell.agent, test_set="mu=0.45",
                                            init="paper"))
        else:
            benchmark = run_chunk(Cell(cell.agent, "paper", "paper", len(seeds), seeds[0]), seeds)
            expected = [dict(r, test_set="scale=1") for r in benchmark]
        assert _without_timing(results[cell]) == _without_timing(read_cell(_store(tmp_path, expected)))


def _store(tmp_path, rows):
    path = tmp_path / "expected.csv"
    write_rows(path, rows)  # typed and rounded as a stored cell is
    return path


def test_a_resume_skips_stored_cells_and_runs_the_missing_one(tmp_path, monkeypatch):
    cells = rb.make_sweep_cells(["random"], {"mu": [0.3, 0.5], "placement": [2.0]}, "wide", 3, 50)
    first = rb.run_sweep(cells, tmp_path, progress=False, log=lambda m: None)
    (tmp_path / cells[1].filename).unlink()
    real, calls = run_chunk, []
    monkeypatch.setattr(runner, "run_chunk", lambda cell, seeds: (calls.append(cell), real(cell, seeds))[1])
    logs = []
    again = rb.run_sweep(cells, tmp_path, progress=False, log=logs.append)
    assert set(calls) == {cells[1]} and "2 of 3 cells already stored" in logs[0]
    for cell in cells:
        assert _without_timing(again[cell]) == _without_timing(first[cell])
    calls.clear()
    rb.run_sweep(cells, tmp_path, progress=False, log=lambda m: None)
    assert calls == []


def test_a_harness_failure_stops_the_run_and_keeps_the_stored_cells(tmp_path, monkeypatch):
    real = rb.make_sweep_env

    def broken(parameter, value, *args):
        if value == 0.5:
            raise RuntimeError("no such env")
        return real(parameter, value, *args)

    monkeypatch.setattr(rb, "make_sweep_env", broken)
    monkeypatch.setattr(runner, "_WORKER_ENVS", {})
    cells = rb.make_sweep_cells(["random"], {"mu": [0.3, 0.5]}, "paper", 2, 0)
    with pytest.raises(HarnessError, match=r"mu=0.5 / paper: loading the agent, making the env or "
                       r"warming them up failed: RuntimeError\('no such env'\)"):
        rb.run_sweep(cells, tmp_path, progress=False, log=lambda m: None)
    assert [p.name for p in tmp_path.iterdir()] == [cells[0].filename]


def test_jam_free_successes_are_counted_from_the_rows():
    (cell,) = rb.make_sweep_cells(["ppo:paper:seed0"], {"mu": [0.45]}, "paper", 4, 0, env_id=ENV_ID_V1)
    rows = [{"seed": i, "success": s, "jams": j, "outcome": "success" if s else "out_of_pushes", "pushes": 3,
             "elapsed_s": 1.0, "position_error_um": 1.0, "angle_error_deg": 1.0, "decision_ms": "1.0",
             "episode_s": 0.1, "episode_cpu_s": 0.1}
            for i, (s, j) in enumerate([(1, 0), (1, 2), (0, 1), (1, 0)])]
    s = rb.summarize_cell(cell, rows)
    assert (s["successes"], s["jam_free_successes"], s["in_range"], s["env_id"]) == (3, 2, False, ENV_ID_V1)
    assert s["ci95"] == pytest.approx(list(wilson(3, 4)))


def test_a_tiny_run_writes_the_summary(script, tmp_path, capsys):
    out = tmp_path / "rob"
    argv = ["--agents", "random,margin-planner", "--parameters", "mu,scale", "--values", "mu=0.3,0.5",
            "--values", "scale=0,1", "--episodes", "2", "--workers", "1", "--out", str(out)]
    assert script.main(argv) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["command"].endswith("scripts/robustness.py " + " ".join(argv))
    assert len(doc["cells"]) == 8 and all(REQUIRED_CELL_KEYS <= set(c) for c in doc["cells"])
    assert {(c["agent"], c["parameter"], c["value"], c["in_range"]) for c in doc["cells"]} == {
        ("random", "mu", 0.3, None), ("random", "mu", 0.5, None), ("random", "scale", 0.0, None),
        ("random", "scale", 1.0, None), ("margin-planner", "mu", 0.3, True),
        ("margin-planner", "mu", 0.5, False), ("margin-planner", "scale", 0.0, True),
        ("margin-planner", "scale", 1.0, True)}
    assert doc["design_ranges"]["mu"] == {"paper": [0.3, 0.36]}
    assert doc["plots"] == ["mu.png", "scale.png"]
    assert {p.name for p in out.iterdir()} >= {"summary.json", "report.md", "episodes.csv.gz", "mu.png",
                                              "scale.png", "cells"}
    report = (out / "report.md").read_text()
    assert "## mu:" in report and "## scale:" in report and "![mu.png](mu.png)" in report
    assert "already stored" not in capsys.readouterr().err
    assert script.main(argv) == 0
    assert "8 of 8 cells already stored" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--parameters", "friction"], "unknown parameter 'friction'"),
    (["--values", "mu"], "write PARAM=v1,v2"),
    (["--parameters", "mu", "--values", "scale=1"], "which --parameters leaves out"),
    (["--agents", " , "], "names no agent"),
])
def test_script_rejects_bad_options(script, argv, message, capsys, tmp_path):
    assert message in usage_error(script, [*argv, "--out", str(tmp_path)], capsys)


def test_an_interrupt_exits_130_and_a_harness_error_1(script, tmp_path, monkeypatch, capsys):
    argv = ["--agents", "random", "--parameters", "mu", "--values", "mu=0.3", "--episodes", "1",
            "--workers", "1", "--out", str(tmp_path)]

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(script, "run_sweep", interrupted)
    assert script.main(argv) == 130 and "interrupted: 0 of 1 cells are stored" in capsys.readouterr().err

    def broken(*args, **kwargs):
        raise HarnessError("the env broke")

    monkeypatch.setattr(script, "run_sweep", broken)
    assert script.main(argv) == 1 and "error: the env broke" in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def test_workers_give_the_rows_of_a_serial_run(tmp_path):
    cells = rb.make_sweep_cells(["random"], {"mu": [0.5], "sensing": [4.0]}, "paper", 4, 11)
    serial = rb.run_sweep(cells, tmp_path / "serial", progress=False, log=lambda m: None)
    parallel = rb.run_sweep(cells, tmp_path / "parallel", workers=2, chunk_size=2, progress=False,
                            log=lambda m: None)
    for cell in cells:
        assert _without_timing(parallel[cell]) == _without_timing(serial[cell])


def test_v2_is_the_default_env():
    (cell,) = rb.make_sweep_cells(["random"], {"mu": [0.3]}, "paper", 1, 0)
    assert cell.env_id == ENV_ID_V2 and cell.test_set == "mu=0.3"
    (cell,) = rb.make_sweep_cells(["random"], {"mu": [0.3]}, "paper", 1, 0, engine="pymunk")
    assert cell.test_set == "mu=0.3@pymunk" and cell.base_test_set == "paper@pymunk"
    assert rb.make_sweep_env("mu", 0.3, engine="pymunk").unwrapped.config.backend == "pymunk"
