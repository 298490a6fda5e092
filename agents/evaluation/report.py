"""The benchmark's outputs: ``summary.json``, ``episodes.csv``, ``report.md`` and the plots
(:func:`write_outputs`)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.episodes import DEFAULT_ENV_ID, TEST_SET_NAMES
from agents.evaluation.runner import Cell, write_rows
from agents.evaluation.statistics import (
    _agent_order,
    pairwise_mcnemar,
    seed_spread,
    summarize,
    train_test_matrix,
)
from meso_gym.envs import ENV_ID_V2
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM

__all__ = [
    "cell_table", "report_lines", "write_outputs"
]


# ---- outputs -------------------------------------------------------------------------------
def _fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def cell_table(summary: Sequence[dict]) -> list[str]:
    """The markdown table of every cell (what the script prints)."""
    lines = ["| agent | test set | init | episodes | successes | rate | Wilson 95 % | pushes (mean / "
             "median, successes) | elapsed s (median, successes) | jams | jam-free successes | FOV exits "
             "| out of pushes "
             "| agent errors | decision ms (median / max) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        rate, ci = ("**error**", "every episode an agent error") if s["rate"] is None else (
            f"{s['rate']:.3f}", f"[{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]")
        lines.append(
            f"| {s['agent']} | {s['test_set']} | {s['init']} | {s['episodes']} | {s['successes']} | "
            f"{rate} | {ci} | "
            f"{_fmt(s['mean_pushes'])} / {_fmt(s['median_pushes'], '.1f')} | "
            f"{_fmt(s['median_elapsed_s'], '.1f')} | {s['jams']} | {s.get('jam_free_successes', '-')} | "
            f"{s['fov_exits']} | "
            f"{s['out_of_pushes']} | {s['agent_errors']} | "
            f"{_fmt(s['decision_ms']['median'], '.1f')} / {_fmt(s['decision_ms']['max'], '.0f')} |")
    return lines


def _intro_lines(meta: dict, summary: Sequence[dict]) -> list[str]:
    """The report's title and opening: the command, the run, the env, CPU time, notes and
    the cells that measured nothing."""
    lines = ["# Benchmark: the planner against PPO and baselines", "",
             f"Command: `{meta['command']}`", "",
             f"Wall time {meta['wall_s']:.0f} s with {meta['workers']} worker process(es)"
             + (f" ({meta['cells_resumed']} of the cells read back from an earlier run's store, "
                f"`cells/`)" if meta.get("cells_resumed") else "")
             + f"; {len(summary)} cells, episode `i` of every agent in a cell on seed "
             f"`seed_start + i` (common seeds: the same parameter, sensing, placement and "
             f"initial-pose draws for every agent). Success: the true centre within "
             f"{GOAL_POSITION_TOL_UM:.0f} µm and the orientation within "
             f"{math.degrees(GOAL_ANGLE_TOL_RAD):.0f}° of the slot, in at most the env's push limit.",
             "", f"Env `{meta.get('env_id', DEFAULT_ENV_ID)}`: " + (
                 "a jammed push ends the episode as a failure (`jammed`)." if meta.get(
                     "env_id", DEFAULT_ENV_ID) == ENV_ID_V2 else
                 "a jam costs only its time (v1); `jam-free successes` count the successes of "
                 "episodes without one."), ""]
    n_episodes = sum(s["episodes"] for s in summary)
    cpu_s = sum(s["episode_cpu_s"]["mean"] * s["episodes"] for s in summary)
    lines += [f"CPU time of the episodes {cpu_s:.0f} s ({1000 * cpu_s / max(1, n_episodes):.0f} ms "
              f"per episode; by cell in `summary.json`, `episode_cpu_s`, and wall time `episode_s`).",
              ""]
    if meta.get("notes"):
        lines += [f"* {n}" for n in meta["notes"]] + [""]
    errored = [s for s in summary if s["rate"] is None]
    if errored:
        lines += [f"**{len(errored)} cell(s) measured nothing: every episode ended in an agent error** "
                  "(see Agent errors below): " + ", ".join(
                      f"`{s['agent']}` on {s['test_set']}/{s['init']}" for s in errored) + ".", ""]
    return lines


def _mcnemar_lines(tests: Sequence[dict]) -> list[str]:
    """The section of the paired comparisons (none without tests)."""
    if not tests:
        return []
    lines = ["## Paired comparisons (exact McNemar)", "",
             "On the common seeds of a cell: `a only` episodes solved by `a` and not by "
             "`b`, `b only` the reverse; two-sided exact McNemar test "
             f"(`binomtest(a_only, a_only + b_only, 0.5)`). The {len(tests)} tests of this "
             "report are one family: `p (Holm)` is the Holm–Bonferroni adjusted p-value, the "
             "one to compare with α (the raw `p` of one test among many is not).", "",
             "| test set | init | a | b | pairs | both | a only | b only | neither | p | p (Holm) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in tests:
        lines.append(f"| {t['test_set']} | {t['init']} | {t['a']} | {t['b']} | {t['pairs']} | "
                     f"{t['both']} | {t['a_only']} | {t['b_only']} | {t['neither']} | "
                     f"{t['p_value']:.3g} | {t['p_holm']:.3g} |")
    lines.append("")
    return lines


def _matrix_lines(matrices: dict, plots: Sequence[str]) -> list[str]:
    """The train × test sections: PPO by training set, the planner by the set it is built for."""
    lines: list[str] = []
    for kind, title in (("ppo", "PPO by training set"),
                        ("planner", "the planner by the set it is built for")):
        m = matrices.get(kind) or {}
        if not m:
            continue
        lines += [f"## Train × test: {title}", ""]
        for init, rows in m.items():
            tests_seen = [t for t in TEST_SET_NAMES if any(t in r for r in rows.values())]
            lines += [f"`init={init}`, success rate (rows: agent, columns: test set):", "",
                      "| agent | " + " | ".join(tests_seen) + " |",
                      "|---|" + "---|" * len(tests_seen)]
            for agent in sorted(rows, key=_agent_order):
                lines.append(f"| {agent} | " + " | ".join(
                    ("-" if t not in rows[agent] else "error" if rows[agent][t]["rate"] is None
                     else f"{rows[agent][t]['rate']:.3f}")
                    for t in tests_seen) + " |")
            lines.append("")
        if "train_test.png" in plots:
            lines += ["![train_test.png](train_test.png)", ""]
    return lines


def _seed_spread_lines(summary: Sequence[dict]) -> list[str]:
    """The section of PPO's success across training seeds (none without several seeds)."""
    spread = seed_spread(summary)
    if not spread:
        return []
    lines = ["## PPO across training seeds", "",
             "Success of each committed training seed (`ppo:<set>:seed<k>`, "
             "`ppo-v2:<set>:seed<k>`), with the "
             "median and range over seeds.", "",
             "| agent (trained on) | test set | init | seeds | rates | median | range |",
             "|---|---|---|---|---|---|---|"]
    for g in spread:
        lines.append(f"| {g.get('agent', 'ppo:' + g['train_set'])} | {g['test_set']} | {g['init']} | "
                     f"{', '.join(map(str, g['seeds']))} | "
                     f"{', '.join(f'{r:.3f}' for r in g['rates'])} | {g['median']:.3f} | "
                     f"[{g['min']:.3f}, {g['max']:.3f}] |")
    lines.append("")
    return lines


def _final_error_lines(summary: Sequence[dict], plots: Sequence[str]) -> list[str]:
    """The section of the final position and angle errors."""
    lines = ["## Final errors", "",
             "Distance of the final true centre from the slot and orientation error (mod π), "
             "over all episodes of the cell.", "",
             "| agent | test set | init | position µm (median / p90) | angle ° (median / p90) |",
             "|---|---|---|---|---|"]
    for s in summary:
        p, a = s["position_error_um"], s["angle_error_deg"]
        lines.append(f"| {s['agent']} | {s['test_set']} | {s['init']} | {_fmt(p['median'], '.1f')} / "
                     f"{_fmt(p['p90'], '.1f')} | {_fmt(a['median'], '.2f')} / {_fmt(a['p90'], '.2f')} |")
    return lines + [""] + [f"![{p}]({p})" for p in plots if p == "final_errors.png"] + [""]


def _agent_error_lines(results: dict[Cell, list[dict]]) -> list[str]:
    """The section of the episodes an agent's exception ended (none without any)."""
    errors = [(c, r) for c, rows in results.items() for r in rows if r["outcome"] == "agent_error"]
    if not errors:
        return []
    lines = ["## Agent errors", "",
             "Episodes ended by an exception of the agent (counted as failures); the last "
             "line of each traceback, with the seeds (full tracebacks in `episodes.csv`):", ""]
    grouped: dict[tuple[str, str], list[str]] = {}
    for c, r in errors:
        last = r["error"].strip().splitlines()[-1]
        grouped.setdefault((c.agent, last), []).append(f"{c.test_set}/{c.init}/{r['seed']}")
    for (agent, last), where in grouped.items():
        shown = ", ".join(where[:12]) + (f" and {len(where) - 12} more" if len(where) > 12 else "")
        lines.append(f"* `{agent}`: `{last}` ({len(where)}: {shown})")
    lines.append("")
    return lines


def report_lines(meta: dict, summary: Sequence[dict], tests: Sequence[dict], matrices: dict,
                 results: dict[Cell, list[dict]], plots: Sequence[str]) -> list[str]:
    """The markdown report."""
    lines = _intro_lines(meta, summary)
    lines += ["## Success by cell", "",
              "Rates with Wilson 95 % intervals; pushes and elapsed time over the successes; "
              "`jams`: jammed pushes; decision time: wall time of each `predict` call, measured "
              "in the workers (contended on a shared machine).", "", *cell_table(summary), ""]
    lines += [f"![{p}]({p})" for p in plots if p == "rates.png"] + [""]
    lines += _mcnemar_lines(tests)
    lines += _matrix_lines(matrices, plots)
    lines += _seed_spread_lines(summary)
    lines += _final_error_lines(summary, plots)
    lines += _agent_error_lines(results)
    return lines


def _plot_rates(summary: Sequence[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    inits = list(dict.fromkeys(s["init"] for s in summary))
    tests = [t for t in TEST_SET_NAMES if any(s["test_set"] == t for s in summary)]
    agents = sorted(dict.fromkeys(s["agent"] for s in summary), key=_agent_order)
    fig, axes = plt.subplots(1, len(inits), figsize=(max(4.5, 1.3 * len(tests) + 0.35 * len(agents))
                                                     * len(inits), 4.2), squeeze=False, sharey=True)
    colors = plt.get_cmap("tab10")
    width = 0.8 / len(agents)
    for ax, init in zip(axes[0], inits, strict=True):
        for j, agent in enumerate(agents):
            xs, ys, lo, hi = [], [], [], []
            for i, t in enumerate(tests):
                s = next((s for s in summary if (s["agent"], s["test_set"], s["init"]) == (agent, t, init)),
                         None)
                if s is None or s["rate"] is None:  # an errored cell has no rate to draw
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(100 * s["rate"])
                lo.append(max(0.0, 100 * (s["rate"] - s["ci95"][0])))  # ≥ 0 up to rounding
                hi.append(max(0.0, 100 * (s["ci95"][1] - s["rate"])))
            ax.bar(xs, ys, width * 0.9, color=colors(j % 10), alpha=0.75, label=agent)
            for x, y, h in zip(xs, ys, hi, strict=True):
                label = f"{y:.0f}" if y in (0.0, 100.0) or abs(y - round(y)) < 1e-9 else f"{y:.1f}"
                ax.text(x, min(y + h + 1.5, 101), label, ha="center", va="bottom", fontsize=7)
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="none", ecolor="black", capsize=3, lw=1)
        ax.set_xticks(range(len(tests)), [f"test: {t}" for t in tests])
        ax.set_ylim(0, 108)
        ax.set_title(f"init = {init}")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success rate (%), Wilson 95 % interval")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, title="agent")
    n = {s["episodes"] for s in summary}
    fig.suptitle(f"Success rate per agent and test set ({'/'.join(map(str, sorted(n)))} episodes per cell)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_matrices(matrices: dict, path: Path) -> bool:
    import matplotlib.pyplot as plt

    panels = [(kind, init, rows) for kind in ("ppo", "planner")
              for init, rows in (matrices.get(kind) or {}).items()]
    if not panels:
        return False
    cols = len({init for _, init, _ in panels})
    kinds = list(dict.fromkeys(k for k, _, _ in panels))
    fig, axes = plt.subplots(len(kinds), cols, figsize=(4.6 * cols, 1.6 + 0.55 * max(
        len(rows) for _, _, rows in panels) * len(kinds)), squeeze=False)
    inits = list(dict.fromkeys(init for _, init, _ in panels))
    for ax in axes.flat:
        ax.set_visible(False)
    for kind, init, rows in panels:
        ax = axes[kinds.index(kind)][inits.index(init)]
        ax.set_visible(True)
        agents = sorted(rows, key=_agent_order)
        tests = [t for t in TEST_SET_NAMES if any(t in r for r in rows.values())]
        grid = np.full((len(agents), len(tests)), np.nan)
        for i, a in enumerate(agents):
            for j, t in enumerate(tests):
                if t in rows[a] and rows[a][t]["rate"] is not None:
                    grid[i, j] = 100 * rows[a][t]["rate"]
        ax.imshow(grid, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        for i in range(len(agents)):
            for j in range(len(tests)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.0f}%", ha="center", va="center",
                            color="white" if grid[i, j] < 60 else "black", fontsize=9)
        ax.set_xticks(range(len(tests)), tests)
        ax.set_yticks(range(len(agents)), agents)
        ax.set_xlabel("test set")
        ax.set_title(f"{'PPO: trained on' if kind == 'ppo' else 'planner: built for'} (rows), init = {init}",
                     fontsize=9)
    fig.suptitle("Train × test success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _plot_final_errors(results: dict[Cell, list[dict]], path: Path) -> None:
    import matplotlib.pyplot as plt

    cells = list(results)
    inits = list(dict.fromkeys(c.init for c in cells))
    tests = [t for t in TEST_SET_NAMES if any(c.test_set == t for c in cells)]
    agents = sorted(dict.fromkeys(c.agent for c in cells), key=_agent_order)
    fig, axes = plt.subplots(len(tests), len(inits), figsize=(5.2 * len(inits) + 1.5, 4.0 * len(tests)),
                             squeeze=False, sharex=True, sharey=True)
    colors = plt.get_cmap("tab10")
    for cell, rows in results.items():
        ax = axes[tests.index(cell.test_set)][inits.index(cell.init)]
        j = agents.index(cell.agent)
        pos = np.maximum([r["position_error_um"] for r in rows], 0.1)
        ang = np.maximum([r["angle_error_deg"] for r in rows], 0.01)
        ax.scatter(pos, ang, s=7, alpha=0.45, color=colors(j % 10), label=cell.agent, lw=0)
    for (i, t), (k, init) in ((a, b) for a in enumerate(tests) for b in enumerate(inits)):
        ax = axes[i][k]
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axvline(GOAL_POSITION_TOL_UM, color="grey", ls="--", lw=1)
        ax.axhline(math.degrees(GOAL_ANGLE_TOL_RAD), color="grey", ls="--", lw=1)
        ax.set_title(f"test: {t}, init = {init}", fontsize=9)
        ax.grid(alpha=0.2, which="both")
        if i == len(tests) - 1:
            ax.set_xlabel("final position error (µm)")
        if k == 0:
            ax.set_ylabel("final angle error mod π (°)")
    handles = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    order = [a for a in agents if a in handles]
    axes[0][-1].legend([handles[a] for a in order], order, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                       fontsize=8, markerscale=2.5, title="agent")
    fig.suptitle("Final errors (dashed: the success tolerances 76 µm and 5°; success is the "
                 "lower-left box)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, results: dict[Cell, list[dict]], meta: dict, plots: bool = True,
                  gzip_episodes: bool = False) -> dict:
    """Write ``summary.json``, ``episodes.csv`` (``episodes.csv.gz`` with ``gzip_episodes``),
    ``report.md`` and (``plots``) ``rates.png``, ``train_test.png``, ``final_errors.png``
    into ``out``; returns the summary object."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = [summarize(cell, rows) for cell, rows in results.items()]
    tests = pairwise_mcnemar(results)
    matrices = {kind: train_test_matrix(summary, kind) for kind in ("ppo", "planner")}
    written = []
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        _plot_rates(summary, out / "rates.png")
        written.append("rates.png")
        if _plot_matrices(matrices, out / "train_test.png"):
            written.append("train_test.png")
        _plot_final_errors(results, out / "final_errors.png")
        written.append("final_errors.png")
    doc = {**meta, "cells": summary, "mcnemar": tests, "train_test": matrices,
           "ppo_seed_spread": seed_spread(summary), "plots": written}
    (out / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    episodes = out / ("episodes.csv.gz" if gzip_episodes else "episodes.csv")
    write_rows(episodes, [row for rows in results.values() for row in rows])
    (out / ("episodes.csv" if gzip_episodes else "episodes.csv.gz")).unlink(missing_ok=True)
    (out / "report.md").write_text("\n".join(report_lines(meta, summary, tests, matrices, results,
                                                          written)) + "\n")
    return doc
