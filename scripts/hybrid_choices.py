"""Which primitives the hybrid policy picks, beside the planner's choices on the same seeds.

    python scripts/hybrid_choices.py                       # hybrid:paper vs planner:paper
    python scripts/hybrid_choices.py --episodes 50 --out /tmp/choices

Plays ``--hybrid`` (``load_agent("hybrid:paper")``, PPO over :mod:`agents.hybrid`'s
primitives) and ``--planner`` on the same seeds of ``PegInHole-v2`` under the ``paper`` set,
from both starts, and records each push's primitive: the hybrid codec's choice after its
mapping to a valid form (``rotation``, ``t2``, ``x_move``, ``tilt``) and the planner's
decision step (:attr:`meso_gym.planning.planner.Decision.step`). Writes ``<out>/choices.json``
(every episode's sequence and outcome) and ``<out>/choices.md`` (the commonest sequences
of each agent with their success rates, and the two agents' first pushes side by side).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env ids)
from agents.registry import load_agent

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "hybrid"
SEED_START = 700_000_000
"""Apart from training (0…), its evaluations (9e8…) and the tests of evaluate_ppo (8e8…)."""


def _codec(agent):
    return getattr(agent, "codec", None)


def play(agent, spec: str, env: gym.Env, seed: int) -> dict:
    """One episode: the primitive of each push and the outcome."""
    obs, _ = env.reset(seed=seed)
    steps: list[str] = []
    done = False
    info: dict = {}
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        codec = _codec(agent)
        if codec is not None and hasattr(codec, "last_choice"):
            steps.append(str(codec.last_choice))
        else:
            steps.append(str(agent.last_decision.step))
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return {"seed": seed, "steps": steps, "outcome": info.get("outcome"),
            "success": bool(info.get("is_success"))}


def common_sequences(episodes: list[dict], top: int = 6) -> list[tuple[str, int, int]]:
    """The ``top`` commonest push sequences: ``(sequence, episodes, successes)``."""
    counts = Counter(" → ".join(e["steps"]) for e in episodes)
    wins = Counter(" → ".join(e["steps"]) for e in episodes if e["success"])
    return [(seq, n, wins[seq]) for seq, n in counts.most_common(top)]


def write_report(doc: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "choices.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# The hybrid policy's primitives beside the planner's choices", "",
             f"Written by `{doc['command']}`: `{doc['hybrid']}` and `{doc['planner']}` on the same "
             f"{doc['episodes']} seeds from {doc['seed_start']:,} of `meso_gym/PegInHole-v2` (`paper` set) "
             "from each start. A hybrid push is named by the primitive it ran (after the codec's "
             "mapping to a valid form); a planner push by its decision step.", ""]
    for init, runs in doc["starts"].items():
        lines += [f"## Start `{init}`", ""]
        for spec in (doc["hybrid"], doc["planner"]):
            eps = runs[spec]
            ok = sum(e["success"] for e in eps)
            lines += [f"`{spec}`: {ok}/{len(eps)} successes; commonest sequences:", "",
                      "| pushes | episodes | successes |", "|---|---|---|"]
            lines += [f"| {seq} | {n} | {w} |" for seq, n, w in common_sequences(eps)]
            lines.append("")
        pairs = Counter((h["steps"][0], p["steps"][0]) for h, p in
                        zip(runs[doc["hybrid"]], runs[doc["planner"]], strict=True))
        lines += ["First push of each episode, the hybrid's against the planner's (same seed):", "",
                  "| hybrid | planner | episodes |", "|---|---|---|"]
        lines += [f"| {h} | {p} | {n} |" for (h, p), n in pairs.most_common()]
        lines.append("")
    (out / "choices.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hybrid", default="hybrid:paper")
    ap.add_argument("--planner", default="planner:paper")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed-start", type=int, default=SEED_START)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be at least 1, got {args.episodes}")
    try:
        agents = {spec: load_agent(spec) for spec in (args.hybrid, args.planner)}
    except (ValueError, FileNotFoundError) as exc:
        ap.error(str(exc))
    command = "python scripts/hybrid_choices.py " + " ".join(argv if argv is not None else sys.argv[1:])
    doc = {"command": command.strip(), "hybrid": args.hybrid, "planner": args.planner,
           "episodes": args.episodes, "seed_start": args.seed_start, "starts": {}}
    for init in ("paper", "wide"):
        env = gym.make("meso_gym/PegInHole-v2", uncertainty="paper", init=init)
        doc["starts"][init] = {}
        for spec, agent in agents.items():
            seeds = range(args.seed_start, args.seed_start + args.episodes)
            doc["starts"][init][spec] = [play(agent, spec, env, s)
                                         for s in tqdm(seeds, desc=f"{spec}, {init}", leave=False)]
        env.close()
    write_report(doc, args.out)
    print((args.out / "choices.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
