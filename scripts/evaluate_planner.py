"""Evaluate ``planner:<set>`` under each shipped set through the environment: success rate
with a Wilson 95 % interval, decision times, non-robust decisions, failures by cause.

Run: ``.venv/bin/python scripts/evaluate_planner.py [--uncertainty all] [--episodes 1000]
[--workers 2]``; writes ``results/planner_eval.json`` and ``results/planner_eval.md``, and
one JSON per (set, init) cell under ``results/planner_eval_cells/`` so an interrupted run
resumes where it stopped. An exception inside the agent ends its episode as a failure
(cause "agent error", traceback in the JSON) instead of ending the evaluation. Before a
cell, a throwaway planner makes one untimed decision, so that loading the compiled code
is not counted as the first decision's time; the evaluated planner's caches start empty.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.runner import share_cores, threads_per_worker, warm_up
from agents.evaluation.statistics import wilson
from agents.planner import PlannerAgent
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, INIT_REGIONS
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

DEFAULT_SEED = 700_000_000
"""Seed of episode 0: apart from every seed range the project tuned or trained on
(``0…``, ``987654…``, the benchmark's ``1e8…``, PPO's ``8e8…`` and ``9e8…``)."""


def failure_cause(info) -> str:
    """Why an episode failed, from its final true pose: left the view, or which tolerance
    (|y|, |x|, orientation; the first that fails, in that order) it missed."""
    x, y, theta = info["true_pose"]
    dev = abs(((theta + 0.5 * math.pi) % math.pi) - 0.5 * math.pi)
    if not info["in_view"]:
        return "left the view"
    if math.hypot(x, y) > GOAL_POSITION_TOL_UM and abs(y) > abs(x):
        return "y off"
    if math.hypot(x, y) > GOAL_POSITION_TOL_UM:
        return "x off (overshoot)" if x < 0 else "x off (short)"
    if dev > GOAL_ANGLE_TOL_RAD:
        return "orientation off"
    return "other"


BINS = {"x0_um": (1200.0, 1450.0, 1700.0, 1950.0, 2200.0),
        "abs_y0_um": (0.0, 100.0, 200.0, 300.0, 400.0),
        "abs_tilt0_deg": (0.0, 10.0, 20.0, 30.0)}
"""Bin edges of the initial true pose for the success-by-region table."""


def start_features(pose) -> dict:
    """The binned features of an initial true pose: x, |y| and |θ − 90°|."""
    x, y, theta = pose
    return {"x0_um": x, "abs_y0_um": abs(y), "abs_tilt0_deg": abs(math.degrees(theta) - 90.0)}


def by_bins(starts: list, outcomes: list) -> dict:
    """Successes and episodes per bin of each feature of :data:`BINS`."""
    table = {}
    for key, edges in BINS.items():
        rows = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            inside = [ok for f, ok in zip(starts, outcomes, strict=True)
                      if lo <= start_features(f)[key] <= hi]
            rows.append({"low": lo, "high": hi, "episodes": len(inside), "successes": sum(inside)})
        table[key] = rows
    return table


def run_episode(env, agent, seed: int) -> dict:
    """One episode; an exception inside the agent's ``predict`` ends it as a failure
    with its traceback (the evaluation goes on). Decision times in ms."""
    obs, info = env.reset(seed=seed)
    start = [float(v) for v in env.unwrapped.state.true_pose]
    steps, times, robust, error = Counter(), [], Counter(), None
    n = 0
    while True:
        t0 = time.perf_counter()
        try:
            action, _ = agent.predict(obs, deterministic=True)
        except Exception:  # noqa: BLE001  (any agent bug is a failed episode, recorded)
            error = traceback.format_exc()
            break
        times.append(1e3 * (time.perf_counter() - t0))
        decision = getattr(agent, "last_decision", None)
        if decision is not None:
            steps[decision.step] += 1
            robust[str(decision.robust)] += 1
        obs, _, term, trunc, info = env.step(action)
        n += 1
        if term or trunc:
            break
    success = error is None and bool(info.get("is_success", False))
    if error is not None:
        cause = "agent error"
    else:
        cause = None if success else failure_cause(info)
    return {"seed": seed, "start": start, "success": success, "pushes": n, "cause": cause,
            "end": [float(v) for v in env.unwrapped.state.true_pose], "steps": steps,
            "decision_ms": times, "robust": robust, "error": error}


def evaluate(uncertainty: str, init: str, episodes: int, seed0: int, agent=None) -> dict:
    """``episodes`` episodes of the planner built for ``uncertainty`` (or ``agent``) under
    ``uncertainty`` from ``init``, seeds ``seed0…``."""
    env = gym.make("meso_gym/PegInHole-v1", uncertainty=uncertainty, init=init)
    # one untimed episode step by a throwaway planner: loading the compiled code (numba's
    # cache) is the process's start-up, not a decision; the evaluated agent's caches
    # still start empty
    warm_up(PlannerAgent(uncertainty), env)
    agent = PlannerAgent(uncertainty) if agent is None else agent
    successes, pushes, steps_seen, failures, robust = 0, [], Counter(), Counter(), Counter()
    starts, outcomes, failed, times = [], [], [], []
    for ep in tqdm(range(episodes), desc=f"{uncertainty}/{init}"):
        row = run_episode(env, agent, seed0 + ep)
        successes += int(row["success"])
        pushes.append(row["pushes"])
        steps_seen.update(row["steps"])
        robust.update(row["robust"])
        times += row["decision_ms"]
        starts.append(row["start"])
        outcomes.append(row["success"])
        if not row["success"]:
            failures[row["cause"]] += 1
            failed.append({k: row[k] for k in ("seed", "start", "cause", "end", "pushes", "error")})
    low, high = wilson(successes, episodes)
    t = np.asarray(times) if times else np.full(1, np.nan)
    return {"uncertainty": uncertainty, "init": init, "episodes": episodes,
            "seeds": [seed0, seed0 + episodes - 1], "successes": successes,
            "success_rate": successes / episodes, "wilson95": [low, high],
            "mean_pushes": sum(pushes) / len(pushes), "primitive_counts": dict(steps_seen),
            "robust_decisions": dict(robust),
            "decision_ms": {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)),
                            "max": float(np.max(t)), "count": len(times)},
            "init_box": [list(b) for b in INIT_REGIONS[init]], "failures": dict(failures),
            "by_start": by_bins(starts, outcomes), "failed_episodes": failed}


def _cell(args) -> dict:
    uncertainty, init, episodes, seed0, path = args
    row = evaluate(uncertainty, init, episodes, seed0)
    Path(path).write_text(json.dumps(row, indent=1) + "\n")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--uncertainty", default="all",
                    help="comma-separated set names, or 'all' (default): "
                    + ", ".join(UNCERTAINTY_SET_NAMES))
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED,
                    help=f"seed of episode 0 (default {DEFAULT_SEED}, never used to tune)")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes, one cell each")
    ap.add_argument("--fresh", action="store_true", help="recompute cells already stored")
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    sets = UNCERTAINTY_SET_NAMES if args.uncertainty == "all" else [
        x.strip() for x in args.uncertainty.split(",") if x.strip()]
    unknown = [x for x in sets if x not in UNCERTAINTY_SET_NAMES]
    if unknown:
        ap.error(f"unknown uncertainty set(s) {unknown}; known: {', '.join(UNCERTAINTY_SET_NAMES)}")
    if args.episodes < 1 or args.workers < 1:
        ap.error("--episodes and --workers must be >= 1")
    t0 = time.time()
    out = Path(args.out)
    cells_dir = out / "planner_eval_cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    todo, rows = [], {}
    for name in sets:
        for init in ("paper", "wide"):
            path = cells_dir / f"{name}_{init}_{args.episodes}_{args.seed}.json"
            if path.exists() and not args.fresh:
                rows[(name, init)] = json.loads(path.read_text())
                print(f"{name}/{init}: stored in {path}, skipped")
            else:
                todo.append((name, init, args.episodes, args.seed, str(path)))
    todo.sort(key=lambda c: c[1] != "wide")  # the long (wide) cells first
    processes = min(args.workers, len(todo) or args.workers)
    if todo:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes, initializer=share_cores, initargs=(processes,)) as pool:
            for row in pool.imap_unordered(_cell, todo):
                rows[(row["uncertainty"], row["init"])] = row
    rows = [rows[(name, init)] for name in sets for init in ("paper", "wide")]
    meta = {"command": " ".join([Path(sys.executable).name, *sys.argv]),
            "wall_s": round(time.time() - t0, 1), "cpus": os.cpu_count(),
            "numba_threads_per_worker": threads_per_worker(processes),
            "results": rows}
    (out / "planner_eval.json").write_text(json.dumps(meta, indent=2) + "\n")
    lines = ["# Planner agent through the environment", "",
             f"Command: `{meta['command']}` (wall {meta['wall_s']} s; stored cells are reused)", "",
             f"{processes} worker process(es) on {meta['cpus']} CPUs, the planner's batched "
             f"pushes on {meta['numba_threads_per_worker']} numba thread(s) each: decision times "
             "are per decision with that share of the machine.", "",
             "Each row is `planner:<set>` under that same set, on seeds never used to tune it.", "",
             "| uncertainty | init | episodes | successes | rate | Wilson 95 % | mean pushes | "
             "decision ms median / max | non-robust decisions | agent errors |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = r["decision_ms"]
        nonrobust = r["robust_decisions"].get("False", 0)
        total = sum(r["robust_decisions"].values())
        lines.append(f"| {r['uncertainty']} | {r['init']} | {r['episodes']} | {r['successes']} | "
                     f"{r['success_rate']:.3f} | [{r['wilson95'][0]:.3f}, {r['wilson95'][1]:.3f}] | "
                     f"{r['mean_pushes']:.2f} | {t['median']:.1f} / {t['max']:.0f} | "
                     f"{nonrobust} of {total} | {r['failures'].get('agent error', 0)} |")
    lines += ["", "Initial regions (uniform boxes of the true pose, `init=` of the env):", ""]
    for r in rows:
        lo, hi = r["init_box"]
        lines.append(f"* `{r['init']}`: x in [{lo[0]:.1f}, {hi[0]:.1f}] um, y in [{lo[1]:.1f}, "
                     f"{hi[1]:.1f}] um, theta in [{math.degrees(lo[2]):.1f}, "
                     f"{math.degrees(hi[2]):.1f}] deg; failures by cause: "
                     + (", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "none"))
    names = {"x0_um": "x0 (um)", "abs_y0_um": "abs(y0) (um)", "abs_tilt0_deg": "abs(theta0 - 90) (deg)"}
    for r in rows:
        if r["init"] != "wide" and not r["failed_episodes"]:
            continue
        lines += ["", f"Success by initial true pose, `{r['uncertainty']}` / `{r['init']}` "
                  "(each feature binned alone):", "",
                  "| feature | bin | episodes | successes | rate |", "|---|---|---|---|---|"]
        for key, bins in r["by_start"].items():
            for b in bins:
                rate = b["successes"] / b["episodes"] if b["episodes"] else math.nan
                lines.append(f"| {names[key]} | [{b['low']:.0f}, {b['high']:.0f}] | {b['episodes']} "
                             f"| {b['successes']} | {rate:.3f} |")
        if r["failed_episodes"]:
            shown = r["failed_episodes"][:20]
            lines += ["", f"Failed episodes ({len(shown)} of {len(r['failed_episodes'])} shown; "
                      "seed: initial true pose x um, y um, theta deg -> cause; all in the JSON, "
                      "tracebacks included):", ""]
            lines += [f"* {f['seed']}: ({f['start'][0]:.0f}, {f['start'][1]:.0f}, "
                      f"{math.degrees(f['start'][2]):.1f}) -> {f['cause']}" for f in shown]
    (out / "planner_eval.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
