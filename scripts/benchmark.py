"""The benchmark: the paper's planner against PPO and baselines, success rates side by side.

Every agent (an ``agents.load_agent`` spec) plays every test set and initial region of
``meso_gym/PegInHole-v2`` (a jammed push ends the episode as a failure; ``--env v1`` for
the published v1 figures) on common seeds (episode ``i`` of each agent uses seed
``seed_start + i``); the script writes ``summary.json`` (one entry per cell),
``episodes.csv``, ``report.md`` and plots into ``--out`` and prints the table. Finished
cells are kept under ``OUT/cells/`` and a rerun skips them (``--fresh`` runs them again).

Run:

* ``.venv/bin/python scripts/benchmark.py``: the small default (the README's main
  command): the planner, the committed PPO model, the margin and nominal planners and
  random on the ``paper`` set, both inits, 300 episodes per cell;
* ``.venv/bin/python scripts/benchmark.py --full``: every planner, every committed learned
  agent (flat PPO trained on v1 and on v2, the hybrid: each one's selected seed) and the
  baselines on every set and init, and each training seed of the v2-trained agents on its
  own set, 1,000 episodes per cell, into ``results/benchmark_full_v2/`` (``--env v1``:
  every seed of the v1 PPO on every set, into ``results/benchmark_full/``);
* or choose: ``--agents planner:paper,ppo:paper --test-sets paper,2x --init wide
  --episodes 500 --seed-start 100000000 --workers 2 --out DIR``;
* ``--scheduler tcp://HOST:8786``: the episodes in shards on a Dask cluster (a ``dask
  scheduler`` and ``dask worker ADDRESS --nthreads 1`` processes on any machines;
  ``local:N`` for N worker processes here), the same rows as a local run; finished shards
  are kept under ``OUT/cells/shards/`` and a rerun sends only the missing ones
  (docs/distributed.md, :mod:`agents.evaluation.distributed`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

from agents.distributed import environment_fingerprint, parse_scheduler
from agents.evaluation.distributed import shard_dir
from agents.evaluation.episodes import DEFAULT_ENV_ID, ENV_IDS, check_inits, check_test_sets
from agents.evaluation.report import cell_table, write_outputs
from agents.evaluation.runner import make_cells, run_cells_for_script, stored_rows
from agents.evaluation.statistics import check_agents_load
from agents.registry import load_agent, parse_spec, parse_specs
from agents.signals import handle_stop_signals
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

DEFAULT_AGENTS = ("planner:paper", "hybrid:paper", "ppo-v2:paper", "ppo:paper", "margin-planner",
                  "nominal-planner", "random")
"""The default run's agents: PPO over the planner's primitives (``hybrid``, trained on v2),
flat PPO trained on v2 (where a jam fails, as in the test) and flat PPO trained on v1
(where a jam cost only its time); on ``--env v1`` the v1 one alone. A learned agent
without a committed model is left out, with a note."""
DEFAULT_EPISODES = 300
"""Episodes per cell of the default run: Wilson 95 % intervals of at most ±5.6 points
(±3.4 at a 90 % rate)."""
FULL_EPISODES = 1000
DEFAULT_SEED_START = 100_000_000
"""Seed of episode 0: apart from PPO's training seeds (``0…``, one per sub-env), its
training-time evaluation (``9e8…``) and ``scripts/evaluate_ppo.py``'s test (``8e8…``)."""


def committed_ppo(sets, every_seed: bool = False, kind: str = "ppo") -> tuple[list[str], list[str]]:
    """``<kind>:<set>`` (``ppo`` or ``ppo-v2``) for each set with a committed model (and with
    ``every_seed``, ``<kind>:<set>:seed<k>`` for each committed training seed), and a note for
    each set without."""
    from agents.ppo_agent import PPO_MODELS, committed_seeds

    found, notes = [], []
    for name in sets:
        try:
            load_agent(f"{kind}:{name}")
        except FileNotFoundError as exc:
            notes.append(f"{kind}:{name} not run: {exc}")
            continue
        found.append(f"{kind}:{name}")
        if every_seed:
            found += [f"{kind}:{name}:seed{k}" for k in committed_seeds(name, PPO_MODELS[kind])]
    return found, notes


def cluster_notes(cluster: dict) -> list[str]:
    """The report's notes on a run on a Dask cluster
    (:func:`agents.evaluation.distributed.run_cells_distributed`'s ``info``): where the episodes
    ran and the workers' warm-up, apart from the episodes' times."""
    workers = cluster["workers"]
    hosts = sorted({w["host"] for w in workers.values()})
    warm = [w["warm_up_s"] for w in workers.values()]
    notes = [f"Run on the Dask cluster `{cluster['scheduler']}`: {len(workers)} worker process(es) on "
             f"{len(hosts)} host(s) ran {cluster['shards_run']} shard(s)"
             + (f" ({cluster['shards_resumed']} more read back from an earlier run's store)"
                if cluster["shards_resumed"] else "")
             + (f"; {len(cluster['lost'])} worker(s) left during the run, their shards run again elsewhere"
                if cluster["lost"] else "") + "."]
    if warm:
        notes.append(f"Warm-up (loading and compiling the agents, once per worker before its first shard, "
                     f"not in the episodes' times): {sum(warm):.1f} s over the workers, at most "
                     f"{max(warm):.1f} s on one (per worker in `summary.json`, `distributed.workers`).")
    if cluster["refused"]:
        notes.append(f"{len(cluster['refused'])} worker(s) refused, given no work: "
                     + "; ".join(f"`{a}`: {r}" for a, r in cluster["refused"].items()))
    return notes


def main(argv=None) -> int:
    handle_stop_signals()  # Ctrl-C, kill -INT, kill -TERM: workers stopped, stored cells kept
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", help="comma-separated agent specs: planner:<set>, margin-planner[:<set>], "
                    "nominal-planner, ppo:<set>, ppo:<set>:seed<k>, ppo:<run folder>, random (default: "
                    + ",".join(DEFAULT_AGENTS) + ", ppo:paper only if a model is committed)")
    ap.add_argument("--test-sets", help="comma-separated test sets, of " + ", ".join(UNCERTAINTY_SET_NAMES)
                    + ", each also as <set>@pymunk (the same episodes on the pymunk engine) "
                    "(default: paper; --full: all quasi-static sets)")
    ap.add_argument("--init", help="comma-separated initial regions, paper and/or wide (default: both)")
    ap.add_argument("--episodes", type=int, help=f"episodes per cell (default {DEFAULT_EPISODES}; "
                    f"--full: {FULL_EPISODES})")
    ap.add_argument("--seed-start", type=int, default=DEFAULT_SEED_START,
                    help=f"seed of episode 0 (default {DEFAULT_SEED_START})")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 8),
                    help="worker processes (default: the CPU count, at most 8; 1: no subprocess)")
    ap.add_argument("--chunk-size", type=int, help="episodes per worker task, or per shard with --scheduler "
                    "(default: automatic)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="run the episodes on the Dask cluster of this "
                    "scheduler (tcp://HOST:8786), or on local:N worker processes, instead of --workers "
                    "(docs/distributed.md)")
    ap.add_argument("--out", help="output folder (default results/benchmark; --full: "
                    "results/benchmark_full_v2, with --env v1 results/benchmark_full)")
    ap.add_argument("--full", action="store_true", help="the full run: every planner, every committed "
                    "learned agent (its selected seed), every margin planner, nominal-planner and "
                    "random on every set and init, and each training seed of the v2-trained agents "
                    f"on its own set (v1: every seed on every set), {FULL_EPISODES} episodes")
    ap.add_argument("--env", choices=sorted(ENV_IDS), default=next(k for k, v in ENV_IDS.items()
                                                                   if v == DEFAULT_ENV_ID),
                    help="the env version: v2 (default: a jammed push ends the episode as a failure, "
                    "the event-driven integrator) or v1 (jams cost only their time, fixed steps: the "
                    "published v1 figures)")
    ap.add_argument("--fresh", action="store_true", help="run every cell again, ignoring stored ones")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--gzip-episodes", action="store_true", help="write episodes.csv.gz instead of "
                    "episodes.csv (--full does)")
    args = ap.parse_args(argv)
    t0 = time.time()
    notes: list[str] = []
    own_set_seeds: list[str] = []  # agents that play only the set they were trained on
    try:
        test_sets = check_test_sets(args.test_sets.split(",") if args.test_sets else
                                    (UNCERTAINTY_SET_NAMES if args.full else ["paper"]))
        inits = check_inits(args.init.split(",") if args.init else ["paper", "wide"])
        if args.agents is not None:
            agents = parse_specs(args.agents)
        elif args.full:
            # v1: every seed of the v1 PPO on every set. v2: the selected seed of each
            # learned agent on every set, and each of its training seeds on its own set
            ppo, notes = committed_ppo(UNCERTAINTY_SET_NAMES, every_seed=args.env == "v1")
            if args.env != "v1":
                for kind in ("ppo-v2", "hybrid"):
                    more, more_notes = committed_ppo(UNCERTAINTY_SET_NAMES, every_seed=True, kind=kind)
                    own_set_seeds += [a for a in more if parse_spec(a)[2] is not None]
                    ppo = [a for a in more if parse_spec(a)[2] is None] + ppo
                    notes = more_notes + notes
            agents = ([f"planner:{s}" for s in UNCERTAINTY_SET_NAMES] + ppo
                      + [f"margin-planner:{s}" for s in UNCERTAINTY_SET_NAMES]
                      + ["nominal-planner", "random"])
        else:
            ppo, notes = committed_ppo(["paper"])
            if args.env != "v1":
                for kind in ("ppo-v2", "hybrid"):
                    more, more_notes = committed_ppo(["paper"], kind=kind)
                    ppo, notes = more + ppo, more_notes + notes
            agents = [a for a in DEFAULT_AGENTS if not a.startswith(("ppo:", "ppo-v2:", "hybrid:"))]
            agents[1:1] = ppo
    except ValueError as exc:
        ap.error(str(exc))
    if not check_agents_load(agents, notes, explicit=bool(args.agents)):
        return 2
    episodes = args.episodes if args.episodes is not None else (FULL_EPISODES if args.full
                                                                else DEFAULT_EPISODES)
    full_out = "results/benchmark_full" if args.env == "v1" else "results/benchmark_full_v2"
    out = Path(args.out or (full_out if args.full else "results/benchmark"))
    try:
        cells = make_cells(agents, test_sets, inits, episodes, args.seed_start, ENV_IDS[args.env])
        for spec in own_set_seeds:
            if parse_spec(spec)[1] in test_sets:
                cells += make_cells([spec], [parse_spec(spec)[1]], inits, episodes, args.seed_start,
                                    ENV_IDS[args.env])
    except ValueError as exc:
        ap.error(str(exc))
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.chunk_size is not None and args.chunk_size < 1:
        ap.error(f"--chunk-size must be >= 1, got {args.chunk_size}")
    if args.scheduler:
        try:
            parse_scheduler(args.scheduler)
        except ValueError as exc:
            ap.error(str(exc))
    cells_dir = out / "cells"
    if args.fresh:
        for cell in cells:
            (cells_dir / cell.filename).unlink(missing_ok=True)
            shutil.rmtree(shard_dir(cell, cells_dir), ignore_errors=True)
    print(f"{ENV_IDS[args.env]}: {len(agents)} agents ({', '.join(agents)}) x test sets "
          f"{', '.join(test_sets)} x init {', '.join(inits)}"
          + (f", and {len(own_set_seeds)} training seeds on their own set" if own_set_seeds else "")
          + f": {len(cells)} cells of {episodes} episodes from seed {args.seed_start}, "
          + (f"on the Dask cluster {args.scheduler}" if args.scheduler else f"{args.workers} worker(s)"),
          file=sys.stderr)
    resumed = sum(stored_rows(cell, cells_dir) is not None for cell in cells)
    cluster: dict = {}
    if args.scheduler:
        from agents.evaluation.distributed import run_cells_distributed

        results = run_cells_for_script(cells, cells_dir, run=run_cells_distributed, scheduler=args.scheduler,
                                       chunk_size=args.chunk_size, info=cluster)
    else:
        results = run_cells_for_script(cells, cells_dir, workers=args.workers, chunk_size=args.chunk_size)
    if isinstance(results, int):
        return results
    if args.scheduler:
        notes = notes + cluster_notes(cluster)
    command = " ".join([Path(sys.executable).name, "scripts/benchmark.py",
                        *(sys.argv[1:] if argv is None else argv)])
    meta = {"command": command, "env_id": ENV_IDS[args.env], "wall_s": round(time.time() - t0, 1),
            "workers": len(cluster["workers"]) if args.scheduler else args.workers,
            "cells_run": len(cells) - resumed, "cells_resumed": resumed,
            "agents": agents + own_set_seeds, "test_sets": test_sets, "inits": inits,
            "episodes": episodes, "seed_start": args.seed_start, "notes": notes,
            "env_fingerprint": cluster.get("env_fingerprint") or environment_fingerprint()}
    if args.scheduler:
        meta["distributed"] = {k: v for k, v in cluster.items() if k != "env_fingerprint"}
    doc = write_outputs(out, results, meta, plots=not args.no_plots,
                        gzip_episodes=args.gzip_episodes or args.full)
    print("\n".join(cell_table(doc["cells"])))
    shown = [t for t in doc["mcnemar"] if t["a"].startswith("planner:")
             and t["b"].startswith(("hybrid:", "ppo-v2:", "ppo:", "nominal-planner", "margin-planner"))]
    if shown:
        print("\nexact McNemar on common seeds, each planner (a) against the learned agents and the margin "
              "and nominal planners (b); every pair in report.md:")
        for t in shown:
            print(f"  {t['test_set']}/{t['init']}: {t['a']} vs {t['b']}: a only {t['a_only']}, "
                  f"b only {t['b_only']}, p = {t['p_value']:.3g} (Holm over the report's "
                  f"{len(doc['mcnemar'])} tests: {t['p_holm']:.3g})")
    for note in notes:
        print(f"note: {note}")
    episodes_file = "episodes.csv.gz" if args.gzip_episodes or args.full else "episodes.csv"
    print(f"\nwrote {out}/summary.json, {episodes_file}, report.md"
          + ("" if args.no_plots else ", " + ", ".join(doc["plots"])) + f" in {time.time() - t0:.0f} s")
    errored = [c for c in doc["cells"] if c["status"] == "error"]
    if errored:
        print(f"error: {len(errored)} cell(s) measured nothing, every episode an agent error: "
              + ", ".join(f"{c['agent']} on {c['test_set']}/{c['init']}" for c in errored)
              + f" (tracebacks in {out}/report.md and {episodes_file})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
