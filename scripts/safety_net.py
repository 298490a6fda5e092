"""The outcomes a refactoring must leave bit-identical, hashed; ``--check`` compares them.

    python scripts/safety_net.py            # record results/safety_net.json
    python scripts/safety_net.py --check    # recompute and compare (exit 1 on a difference)

What is hashed (SHA-256 of the values' bytes, floats as float64):

* **benchmark**: the outcome fields (success, outcome, pushes, elapsed time, jams, final
  pose and errors, decisions) of the first ``--episodes`` episodes of every cell of the
  committed main benchmark (``results/benchmark/``), rerun through the benchmark's own
  episode runner; ``--check`` also compares them with the committed ``episodes.csv`` rows
  (rounded as the CSV stores them);
* **planner**: ``planner:paper`` and ``planner:4x``'s native actions in seeded episodes;
* **rollouts**: seeded rollouts with seeded random actions of the single env
  (``gym.make``), the Gymnasium vector env (``gym.make_vec``) and the SB3 VecEnv
  (:class:`~meso_gym.envs.vector.PegInHoleVecEnv`), for the ``paper``, ``2x`` and ``4x``
  sets and both integrators: observations, rewards, ends and each step's outcome;
* **ppo**: a committed PPO model's deterministic actions on fixed observations.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.evaluation.runner import _csv_row

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "safety_net.json"
BENCHMARK = ROOT / "results" / "benchmark"
OUTCOME_FIELDS = ("success", "outcome", "pushes", "elapsed_s", "jams", "final_x_um", "final_y_um",
                  "final_theta_deg", "position_error_um", "angle_error_deg", "decisions")
SETS = ("paper", "2x", "4x")
INTEGRATORS = ("fixed", "ode")


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if isinstance(a, str):
            h.update(a.encode())
        else:
            a = np.asarray(a)
            h.update(np.ascontiguousarray(a.astype(np.float64) if a.dtype.kind in "fiub" else a.astype(str)))
    return h.hexdigest()[:16]


def _rounded(value) -> str:
    """A row value as ``episodes.csv`` writes it (the benchmark's own formatting)."""
    if isinstance(value, bool):
        return str(int(value))
    return str(_csv_row({"v": value})["v"])


def benchmark_rows(episodes: int) -> tuple[dict[str, str], list[str]]:
    """Each committed main-benchmark cell's first ``episodes`` episodes, rerun: their hash,
    and the differences from the committed CSV."""
    from agents.evaluation.episodes import ENV_IDS
    from agents.evaluation.runner import Cell, run_chunk

    meta = json.loads((BENCHMARK / "summary.json").read_text())
    env_id = meta.get("env_id", ENV_IDS["v2"])
    committed: dict[tuple, list[dict]] = {}
    with open(BENCHMARK / "episodes.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            committed.setdefault((row["agent"], row["test_set"], row["init"]), []).append(row)
    hashes, diffs = {}, []
    for (agent, test_set, init), rows in sorted(committed.items()):
        rows = sorted(rows, key=lambda r: int(r["seed"]))[:episodes]
        seeds = [int(r["seed"]) for r in rows]
        cell = Cell(agent, test_set, init, len(seeds), seeds[0], env_id=env_id)
        fresh = run_chunk(cell, seeds)
        values = [[_rounded(r[f]) for f in OUTCOME_FIELDS] for r in fresh]
        hashes[f"{agent}|{test_set}|{init}"] = _digest(np.array(values))
        for old, new in zip(rows, fresh, strict=True):
            for f in OUTCOME_FIELDS:
                if _rounded(new[f]) != old[f] and not _close(old[f], new[f]):
                    diffs.append(f"{agent} {test_set} {init} seed {old['seed']}: {f} {old[f]} -> {new[f]}")
    return hashes, diffs


def _close(old: str, new) -> bool:
    try:
        return float(old) == float(f"{float(new):.7g}")
    except (TypeError, ValueError):
        return False


def planner_actions(episodes: int = 3) -> dict[str, str]:
    from agents.registry import load_agent

    out = {}
    for spec in ("planner:paper", "planner:4x"):
        agent = load_agent(spec)
        env = gym.make("meso_gym/PegInHole-v2", uncertainty=spec.split(":")[1])
        actions = []
        for seed in range(episodes):
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                action, _ = agent.predict(obs)
                actions.append(np.concatenate([np.ravel(action[k]) for k in sorted(action)]))
                obs, _, term, trunc, _ = env.step(action)
                done = term or trunc
        env.close()
        out[spec] = _digest(np.array(actions))
    return out


def _outcome(info: dict) -> str:
    return str(info.get("outcome", "")) + ("J" if info.get("jammed") else "")


def rollouts(steps: int = 12) -> dict[str, str]:
    from meso_gym.envs.vector import PegInHoleVecEnv

    out = {}
    for uset in SETS:
        for integrator in INTEGRATORS:
            kw = {"uncertainty": uset, "integrator": integrator, "init": "wide"}
            env = gym.make("meso_gym/PegInHole-v1", **kw)
            env.action_space.seed(1)
            obs, _ = env.reset(seed=7)
            rec = []
            for _ in range(steps):
                obs, r, term, trunc, info = env.step(env.action_space.sample())
                rec.append((gym.spaces.flatten(env.observation_space, obs), r, term, trunc, _outcome(info)))
                if term or trunc:
                    obs, _ = env.reset()
            env.close()
            out[f"single|{uset}|{integrator}"] = _digest(
                np.array([x[0] for x in rec]), [x[1] for x in rec], [x[2] for x in rec],
                [x[3] for x in rec], "".join(x[4] for x in rec))

            venv = gym.make_vec("meso_gym/PegInHole-v1", num_envs=3, **kw)
            venv.action_space.seed(2)
            obs, _ = venv.reset(seed=11)
            rec = []
            for _ in range(steps):
                obs, r, term, trunc, info = venv.step(venv.action_space.sample())
                parts = [obs[k] for k in sorted(obs)] if isinstance(obs, dict) else [obs]
                flat = np.concatenate([np.asarray(p, dtype=float).reshape(3, -1) for p in parts], 1)
                rec.append((flat, r, term, trunc))
            venv.close()
            out[f"vector|{uset}|{integrator}"] = _digest(*(np.array([x[i] for x in rec]) for i in range(4)))

            sb3 = PegInHoleVecEnv(num_envs=3, action_format="box", **kw)
            sb3.seed(13)
            obs = sb3.reset()
            rng = np.random.default_rng(3)
            rec = []
            for _ in range(steps):
                actions = rng.uniform(sb3.action_space.low, sb3.action_space.high,
                                      (3, *sb3.action_space.shape)).astype(np.float32)
                obs, r, done, infos = sb3.step(actions)
                rec.append((obs, r, done, "".join(_outcome(i) for i in infos)))
            sb3.close()
            out[f"sb3|{uset}|{integrator}"] = _digest(np.array([x[0] for x in rec]), [x[1] for x in rec],
                                                     [x[2] for x in rec], "".join(x[3] for x in rec))
    return out


def ppo_actions(spec: str = "ppo:paper:seed0", n: int = 32) -> dict[str, str]:
    from agents.registry import load_agent

    agent = load_agent(spec)
    env = gym.make("meso_gym/PegInHole-v2", init="wide")
    actions = []
    for seed in range(n):
        obs, _ = env.reset(seed=1000 + seed)
        action, _ = agent.predict(obs)
        actions.append(np.concatenate([np.ravel(action[k]) for k in sorted(action)]))
    env.close()
    return {spec: _digest(np.array(actions))}


def record(episodes: int) -> tuple[dict, list[str]]:
    bench, diffs = benchmark_rows(episodes)
    return {"episodes_per_cell": episodes, "benchmark": bench, "planner": planner_actions(),
            "rollouts": rollouts(), "ppo": ppo_actions()}, diffs


def compare(old: dict, new: dict) -> list[str]:
    out = []
    for part in ("benchmark", "planner", "rollouts", "ppo"):
        for key in sorted(set(old.get(part, {})) | set(new.get(part, {}))):
            a, b = old.get(part, {}).get(key), new.get(part, {}).get(key)
            if a != b:
                out.append(f"{part} {key}: {a} -> {b}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="compare with results/safety_net.json")
    ap.add_argument("--episodes", type=int, default=20, help="benchmark episodes per cell (default 20)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    doc, diffs = record(args.episodes)
    for d in diffs:
        print(f"differs from the committed episodes.csv: {d}")
    if args.check:
        old = json.loads(args.out.read_text())
        changes = compare(old, doc)
        for c in changes:
            print(f"changed: {c}")
        print("safety net: " + ("identical" if not changes and not diffs else f"{len(changes) + len(diffs)} "
                                "difference(s)"))
        return 1 if changes or diffs else 0
    doc["command"] = "python scripts/safety_net.py " + " ".join(argv if argv is not None else sys.argv[1:])
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}; {len(diffs)} difference(s) from the committed episodes.csv")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
