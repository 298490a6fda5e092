"""The robustness sweep: success against each uncertainty parameter, inside and outside the set.

Each agent (unchanged: built or trained for its own set) plays episodes whose true μ,
β or e_θ/e_x is pinned at a value, or whose sensing bound, placement bound or every
bound at once is set to a multiple of the ``paper`` set's, everything else drawn as in
the ``paper`` set (``agents/evaluation/robustness.py`` says how each value is built). It writes
``summary.json`` (one entry per agent and value: ``agent``, ``parameter``, ``value``,
``in_range``, ``episodes``, ``successes``, ``jam_free_successes``, ``ci95``, ...),
``episodes.csv.gz``, ``report.md`` and one plot per parameter into ``--out``. Finished
cells are kept under ``OUT/cells/`` and a rerun skips them (``--fresh`` runs them again).

Run:

* ``.venv/bin/python scripts/robustness.py``: ``planner:paper``, ``margin-planner``,
  every committed ``hybrid:paper`` seed (PPO over the primitives), ``ppo-v2:paper`` seed
  (trained on v2) and ``ppo:paper`` seed
  (v1), every parameter on its default grid, 100 episodes a
  point, into ``results/robustness/``;
* the pymunk subset: ``--engine pymunk --parameters mu,scale`` (into
  ``results/robustness/pymunk/``);
* or choose: ``--agents planner:paper,ppo:paper:seed0 --parameters mu,scale
  --values mu=0.3,0.4,0.5 --values scale=0,1,2 --episodes 40 --workers 1 --out DIR``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from agents.evaluation.episodes import DEFAULT_ENV_ID, ENV_IDS
from agents.evaluation.robustness import AXES, ENGINES, check_axis, make_sweep_cells, run_sweep, write_outputs
from agents.evaluation.runner import run_cells_for_script, stored_rows
from agents.evaluation.statistics import check_agents_load
from agents.registry import load_agent, parse_spec, parse_specs
from agents.signals import handle_stop_signals

DEFAULT_EPISODES = 100
"""Episodes per cell: Wilson 95 % intervals of at most ±9.6 points."""
DEFAULT_SEED_START = 100_000_000
"""The benchmark's: the ``scale = 1`` cells are the benchmark's ``paper`` cells."""
DEFAULT_AGENTS = ("planner:paper", "margin-planner")
"""The default agents, with every committed ``hybrid:paper:seed<k>``,
``ppo-v2:paper:seed<k>`` and ``ppo:paper:seed<k>`` after them."""


def default_agents() -> tuple[list[str], list[str]]:
    """The default agents that load here, and a note for each that does not."""
    from agents.ppo_agent import PPO_MODELS, committed_seeds

    found, notes = [], []
    ppo = [f"{kind}:paper:seed{k}" for kind in ("hybrid", "ppo-v2", "ppo")
           for k in committed_seeds("paper", PPO_MODELS[kind])]
    for spec in [*DEFAULT_AGENTS, *ppo]:
        try:
            load_agent(spec)
        except (ValueError, FileNotFoundError) as exc:  # e.g. margin-planner before it is registered
            notes.append(f"{spec} not run: {exc}")
            continue
        found.append(spec)
    if not any(parse_spec(a)[0] in ("ppo", "ppo-v2", "hybrid") for a in found):
        notes.append("no ppo:paper seed is committed (models/ppo/paper/seed<k>/best_model.zip)")
    return found, notes


def parse_values(items: list[str] | None) -> dict[str, list[float]]:
    """``--values PARAM=v1,v2,...`` (repeatable) as ``{parameter: values}``."""
    out: dict[str, list[float]] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--values {item!r}: write PARAM=v1,v2,... (e.g. mu=0.3,0.4)")
        check_axis(name.strip())
        try:
            out[name.strip()] = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"--values {item!r}: the values must be numbers") from None
        if not out[name.strip()]:
            raise ValueError(f"--values {item!r} gives no value")
    return out


def main(argv=None) -> int:
    handle_stop_signals()  # Ctrl-C, kill -INT, kill -TERM: workers stopped, stored cells kept
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", help="comma-separated agent specs (default: " + ", ".join(DEFAULT_AGENTS)
                    + " and every committed ppo:paper:seed<k>)")
    ap.add_argument("--parameters", help="comma-separated parameters, of " + ", ".join(AXES)
                    + " (default: all)")
    ap.add_argument("--values", action="append", metavar="PARAM=v1,v2,...",
                    help="the values of one parameter (repeatable; default: its grid in "
                    "agents/evaluation/robustness.py)")
    ap.add_argument("--episodes", type=int, default=DEFAULT_EPISODES,
                    help=f"episodes per cell (default {DEFAULT_EPISODES})")
    ap.add_argument("--seed-start", type=int, default=DEFAULT_SEED_START,
                    help=f"seed of episode 0 (default {DEFAULT_SEED_START})")
    ap.add_argument("--init", default="paper", help="the initial region, paper (default) or wide")
    ap.add_argument("--env", choices=sorted(ENV_IDS), default=next(k for k, v in ENV_IDS.items()
                                                                   if v == DEFAULT_ENV_ID),
                    help="v2 (default: a jammed push ends the episode as a failure) or v1 (jams cost "
                    "only their time; jam_free_successes then differ from successes)")
    ap.add_argument("--engine", choices=ENGINES, default="quasi-static",
                    help="the push engine (default quasi-static; pymunk: the sim-to-sim subset)")
    ap.add_argument("--workers", type=int, default=min(os.cpu_count() or 1, 8),
                    help="worker processes (default: the CPU count, at most 8; 1: no subprocess)")
    ap.add_argument("--chunk-size", type=int, help="episodes per worker task (default: automatic)")
    ap.add_argument("--out", help="output folder (default results/robustness; with --engine pymunk "
                    "results/robustness/pymunk)")
    ap.add_argument("--fresh", action="store_true", help="run every cell again, ignoring stored ones")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    args = ap.parse_args(argv)
    t0 = time.time()
    notes: list[str] = []
    try:
        parameters = [check_axis(p.strip()).name for p in args.parameters.split(",") if p.strip()] \
            if args.parameters else list(AXES)
        if not parameters:
            raise ValueError(f"--parameters {args.parameters!r} names no parameter")
        values = parse_values(args.values)
        extra = sorted(set(values) - set(parameters))
        if extra:
            raise ValueError(f"--values given for {', '.join(extra)}, which --parameters leaves out")
        grid = {p: values.get(p, list(AXES[p].values)) for p in parameters}
        if args.agents is not None:
            agents = parse_specs(args.agents)
        else:
            agents, notes = default_agents()
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        cells = make_sweep_cells(agents, grid, args.init, args.episodes, args.seed_start, ENV_IDS[args.env],
                                 args.engine)
    except ValueError as exc:
        ap.error(str(exc))
    if not check_agents_load(agents, notes, explicit=bool(args.agents)):
        return 2
    out = Path(args.out or ("results/robustness/pymunk" if args.engine == "pymunk" else "results/robustness"))
    cells_dir = out / "cells"
    if args.fresh:
        for cell in cells:
            (cells_dir / cell.filename).unlink(missing_ok=True)
    print(f"{ENV_IDS[args.env]} ({args.engine}): {len(agents)} agents ({', '.join(agents)}) x "
          + ", ".join(f"{p} ({len(v)} values)" for p, v in grid.items())
          + f": {len(cells)} cells of {args.episodes} episodes from seed {args.seed_start}, "
          f"init {args.init}, {args.workers} worker(s)", file=sys.stderr)
    resumed = sum(stored_rows(cell, cells_dir) is not None for cell in cells)
    results = run_cells_for_script(cells, cells_dir, what="sweep", run=run_sweep, workers=args.workers,
                                   chunk_size=args.chunk_size)
    if isinstance(results, int):
        return results
    command = " ".join([Path(sys.executable).name, "scripts/robustness.py",
                        *(sys.argv[1:] if argv is None else argv)])
    meta = {"command": command, "env_id": ENV_IDS[args.env], "engine": args.engine, "init": args.init,
            "episodes": args.episodes, "seed_start": args.seed_start, "wall_s": round(time.time() - t0, 1),
            "workers": args.workers, "cells_run": len(cells) - resumed, "cells_resumed": resumed,
            "agents": agents, "grid": grid, "notes": notes}
    doc = write_outputs(out, results, meta, plots=not args.no_plots)
    print("\n".join(line for line in (out / "report.md").read_text().splitlines()
                    if line.startswith(("|", "## "))))
    print(f"\nwrote {out}/summary.json, episodes.csv.gz, report.md"
          + ("" if args.no_plots else ", " + ", ".join(doc["plots"])) + f" in {time.time() - t0:.0f} s")
    errored = [c for c in doc["cells"] if c["status"] == "error"]
    if errored:
        print(f"error: {len(errored)} cell(s) measured nothing, every episode an agent error: "
              + ", ".join(f"{c['agent']} at {c['parameter']} = {c['value']:g}" for c in errored),
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
