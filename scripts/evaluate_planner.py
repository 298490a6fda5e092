"""Evaluate the planner agent through the environment: success rate with a Wilson 95 % interval.

Run: ``.venv/bin/python scripts/evaluate_planner.py [--episodes 500]``; writes
``results/planner_eval.json`` and ``results/planner_eval.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.planner import PlannerAgent
from agents.stats import wilson
from meso_gym.envs.peg_in_hole import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, INIT_REGIONS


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


def evaluate(uncertainty: str, init: str, episodes: int, seed0: int) -> dict:
    env = gym.make("meso_gym/PegInHole-v1", uncertainty=uncertainty, init=init)
    agent = PlannerAgent(uncertainty)
    successes, pushes, steps_seen, failures = 0, [], Counter(), Counter()
    starts, outcomes, failed = [], [], []
    for ep in tqdm(range(episodes), desc=f"{uncertainty}/{init}"):
        obs, info = env.reset(seed=seed0 + ep)
        start = [float(v) for v in env.unwrapped.state.true_pose]
        n = 0
        while True:
            action, _ = agent.predict(obs, deterministic=True)
            steps_seen[agent.last_decision.step] += 1
            obs, _, term, trunc, info = env.step(action)
            n += 1
            if term or trunc:
                break
        successes += int(info["is_success"])
        pushes.append(n)
        starts.append(start)
        outcomes.append(bool(info["is_success"]))
        if not info["is_success"]:
            failures[failure_cause(info)] += 1
            failed.append({"seed": seed0 + ep, "start": start, "cause": failure_cause(info),
                           "end": [float(v) for v in info["true_pose"]], "pushes": n})
    low, high = wilson(successes, episodes)
    return {"uncertainty": uncertainty, "init": init, "episodes": episodes,
            "seeds": [seed0, seed0 + episodes - 1], "successes": successes,
            "success_rate": successes / episodes, "wilson95": [low, high],
            "mean_pushes": sum(pushes) / len(pushes), "primitive_counts": dict(steps_seen),
            "init_box": [list(b) for b in INIT_REGIONS[init]], "failures": dict(failures),
            "by_start": by_bins(starts, outcomes), "failed_episodes": failed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--uncertainty", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results")
    args = ap.parse_args()
    t0 = time.time()
    rows = [evaluate(args.uncertainty, init, args.episodes, args.seed) for init in ("paper", "wide")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"command": " ".join([Path(sys.executable).name, *sys.argv]),
            "wall_s": round(time.time() - t0, 1), "results": rows}
    (out / "planner_eval.json").write_text(json.dumps(meta, indent=2) + "\n")
    lines = ["# Planner agent through the environment", "",
             f"Command: `{meta['command']}`", "",
             "| uncertainty | init | episodes | successes | rate | Wilson 95 % | mean pushes |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['uncertainty']} | {r['init']} | {r['episodes']} | {r['successes']} | "
                     f"{r['success_rate']:.3f} | [{r['wilson95'][0]:.3f}, {r['wilson95'][1]:.3f}] | "
                     f"{r['mean_pushes']:.2f} |")
    lines += ["", "Initial regions (uniform boxes of the true pose, `init=` of the env):", ""]
    for r in rows:
        lo, hi = r["init_box"]
        lines.append(f"* `{r['init']}`: x in [{lo[0]:.1f}, {hi[0]:.1f}] um, y in [{lo[1]:.1f}, "
                     f"{hi[1]:.1f}] um, theta in [{math.degrees(lo[2]):.1f}, "
                     f"{math.degrees(hi[2]):.1f}] deg; failures by cause: "
                     + (", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "none"))
    names = {"x0_um": "x0 (um)", "abs_y0_um": "abs(y0) (um)", "abs_tilt0_deg": "abs(theta0 - 90) (deg)"}
    for r in rows:
        if r["init"] != "wide":
            continue
        lines += ["", f"Success by initial true pose, `{r['init']}` (each feature binned alone):", "",
                  "| feature | bin | episodes | successes | rate |", "|---|---|---|---|---|"]
        for key, bins in r["by_start"].items():
            for b in bins:
                rate = b["successes"] / b["episodes"] if b["episodes"] else math.nan
                lines.append(f"| {names[key]} | [{b['low']:.0f}, {b['high']:.0f}] | {b['episodes']} "
                             f"| {b['successes']} | {rate:.3f} |")
        if r["failed_episodes"]:
            lines += ["", "Failed episodes (seed: initial true pose x um, y um, theta deg -> cause):", ""]
            lines += [f"* {f['seed']}: ({f['start'][0]:.0f}, {f['start'][1]:.0f}, "
                      f"{math.degrees(f['start'][2]):.1f}) -> {f['cause']}"
                      for f in r["failed_episodes"]]
    (out / "planner_eval.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
