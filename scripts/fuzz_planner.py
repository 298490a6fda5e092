"""Fuzz the planner agent: random observations from the whole observation space.

For each set, ``planner:<set>`` decides on ``--observations`` observations drawn from the
env's observation space (not only reachable ones); every exception and every action
outside the action space is counted, with the first few observations that caused one.
The decision time is recorded too (ms).

Run: ``.venv/bin/python scripts/fuzz_planner.py [--observations 10000] [--uncertainty all]``;
writes ``results/planner_fuzz.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
import traceback
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.runner import share_cores, threads_per_worker
from agents.planner import PlannerAgent
from meso_gym.envs import ENV_ID
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES


def fuzz(args) -> dict:
    uncertainty, n, seed = args
    env = gym.make(ENV_ID, uncertainty=uncertainty)
    agent = PlannerAgent(uncertainty)
    env.observation_space.seed(seed)
    errors, invalid, times, examples = 0, 0, [], []
    for _ in tqdm(range(n), desc=f"fuzz {uncertainty}", leave=False):
        obs = env.observation_space.sample()
        t0 = time.perf_counter()
        try:
            action, _ = agent.predict(obs)
        except Exception:  # noqa: BLE001  (counted and reported)
            errors += 1
            if len(examples) < 5:
                examples.append({"observation": obs.tolist(), "error": traceback.format_exc()})
            continue
        times.append(1e3 * (time.perf_counter() - t0))
        if not env.action_space.contains(action):
            invalid += 1
            if len(examples) < 5:
                examples.append({"observation": obs.tolist(), "action": repr(action)})
    t = np.asarray(times) if times else np.full(1, np.nan)
    return {"uncertainty": uncertainty, "observations": n, "seed": seed, "exceptions": errors,
            "invalid_actions": invalid, "examples": examples,
            "decision_ms": {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)),
                            "max": float(np.max(t))}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--observations", type=int, default=10_000, help="per set")
    ap.add_argument("--uncertainty", default="all")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    sets = UNCERTAINTY_SET_NAMES if args.uncertainty == "all" else args.uncertainty.split(",")
    unknown = [s for s in sets if s not in UNCERTAINTY_SET_NAMES]
    if unknown or args.observations < 1:
        ap.error(f"unknown set(s) {unknown}" if unknown else "--observations must be >= 1")
    t0 = time.time()
    tasks = [(s, args.observations, args.seed) for s in sets]
    processes = min(args.workers, len(tasks))
    with multiprocessing.get_context("spawn").Pool(processes, initializer=share_cores,
                                                   initargs=(processes,)) as pool:
        rows = pool.map(fuzz, tasks)
    command = " ".join(["python", *sys.argv])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "planner_fuzz.json").write_text(json.dumps(
        {"command": command, "wall_s": round(time.time() - t0, 1), "results": rows}, indent=2) + "\n")
    threads = threads_per_worker(processes)
    lines = ["# Planner fuzzing: random observations from the whole observation space", "",
             f"Command: `{command}`", "",
             f"{processes} worker process(es) on {os.cpu_count()} CPUs, the planner's batched "
             f"pushes on {threads} numba thread(s) each.", "",
             "| set | observations | exceptions | actions outside the space "
             "| decision ms median / p90 / max |",
             "|---|---|---|---|---|"]
    for r in rows:
        t = r["decision_ms"]
        lines.append(f"| {r['uncertainty']} | {r['observations']} | {r['exceptions']} | "
                     f"{r['invalid_actions']} | {t['median']:.1f} / {t['p90']:.0f} / {t['max']:.0f} |")
    (out / "planner_fuzz.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 1 if any(r["exceptions"] or r["invalid_actions"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
