"""The benchmark's throughput on a local Dask cluster of 1, 2 and 4 workers (episodes/s).

    .venv/bin/python scripts/distributed_throughput.py
    .venv/bin/python scripts/distributed_throughput.py --agent planner:paper --test-set 4x \
        --init wide --episodes 1000 --workers 1,2,4,8

One cell (default: ``planner:4x`` on the ``2x`` set from the paper's region, about 0.16 s an
episode on one thread) is run from an empty store by the local serial run
(``agents.evaluation.runner.run_cells``, one process on one numba thread, as each worker: the
reference) and then on ``local:N`` for each N, through
``agents.evaluation.distributed.run_cells_distributed`` as ``scripts/benchmark.py --scheduler``
runs it.
On each cluster a first pass on other seeds warms the workers up (their compile-cache load
and agent warm-up, timed apart); the measured pass is then the steady state: the client
connecting and checking its workers, the shards sent, run, sent back and stored, the cell
assembled. Every measured pass must give the serial run's rows (timing columns aside).

Writes ``results/distributed_throughput.json`` and ``.md`` (with the command and the
machine's CPU count and load average: on a shared machine the figures are lower bounds).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import tempfile
import time
from pathlib import Path

from agents.evaluation.distributed import run_cells_distributed
from agents.evaluation.episodes import TIMING_FIELDS
from agents.evaluation.runner import make_cells, run_cells

OUT = Path("results/distributed_throughput")
SEED_START = 100_000_000
"""The benchmark's default first seed (scripts/benchmark.py); the warm-up pass runs seeds from 0."""


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


def measure_cluster(workers: int, cell, warm_cell, root: Path) -> tuple[dict, list[dict]]:
    """One cluster of ``workers`` processes: its start, the warm-up pass, the measured pass."""
    from distributed import LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    start_s = time.perf_counter() - t0
    try:
        quiet = lambda message: None  # noqa: E731
        warm: dict = {}
        run_cells_distributed([warm_cell], root / f"warm{workers}", cluster.scheduler_address,
                              progress=False, log=quiet, info=warm)
        info: dict = {}
        t0 = time.perf_counter()
        rows = run_cells_distributed([cell], root / f"run{workers}", cluster.scheduler_address,
                                     progress=False, log=quiet, info=info)[cell]
        wall_s = time.perf_counter() - t0
    finally:
        cluster.close()
    point = {"workers": workers, "cluster_start_s": round(start_s, 2),
             "warm_up_s_max": round(max((w["warm_up_s"] for w in warm["workers"].values()), default=0.0), 2),
             "wall_s": round(wall_s, 2), "episodes_per_s": round(cell.episodes / wall_s, 2),
             "shards": info["shards_run"],
             "busy_s": round(sum(w["busy_s"] for w in info["workers"].values()), 2)}
    return point, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agent", default="planner:4x")
    ap.add_argument("--test-set", default="2x")
    ap.add_argument("--init", default="paper")
    ap.add_argument("--episodes", type=int, default=150, help="episodes of the measured cell (default 150)")
    ap.add_argument("--workers", default="1,2,4", help="cluster sizes, comma-separated (default 1,2,4)")
    ap.add_argument("--out", default=str(OUT), help=f"output path without suffix (default {OUT})")
    args = ap.parse_args(argv)
    sizes = [int(n) for n in args.workers.split(",")]
    (cell,) = make_cells([args.agent], [args.test_set], [args.init], args.episodes, SEED_START)
    (warm_cell,) = make_cells([args.agent], [args.test_set], [args.init], 2 * max(sizes), 0)
    command = " ".join([Path(sys.executable).name, "scripts/distributed_throughput.py",
                        *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    load_before = os.getloadavg()
    import numba

    numba.set_num_threads(1)  # the serial reference on one thread, as each worker runs
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        run_cells([warm_cell], root / "serial_warm", progress=False, log=lambda m: None)
        t0 = time.perf_counter()
        serial = run_cells([cell], root / "serial", progress=False, log=lambda m: None)[cell]
        serial_s = time.perf_counter() - t0
        points = []
        for n in sizes:
            point, rows = measure_cluster(n, cell, warm_cell, root)
            point["same_rows_as_serial"] = _without_timing(rows) == _without_timing(serial)
            point["speed_up"] = round(serial_s / point["wall_s"], 2)
            points.append(point)
            print(f"local:{n}: {point['episodes_per_s']:.2f} episodes/s ({point['wall_s']:.1f} s), "
                  f"x{point['speed_up']:.2f} the serial run, same rows: {point['same_rows_as_serial']}",
                  file=sys.stderr)
    doc = {"command": command, "cell": {"agent": cell.agent, "test_set": cell.test_set, "init": cell.init,
                                        "episodes": cell.episodes, "seed_start": cell.seed_start},
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "load_average_1min_before": round(load_before[0], 2),
                       "load_average_1min_after": round(os.getloadavg()[0], 2)},
           "serial": {"wall_s": round(serial_s, 2), "episodes_per_s": round(cell.episodes / serial_s, 2)},
           "clusters": points}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# The benchmark on a local Dask cluster: throughput", "",
             f"Command: `{command}`", "",
             f"One cell, `{cell.agent}` on `{cell.test_set}` from `{cell.init}`, {cell.episodes} "
             f"episodes from seed {cell.seed_start}, on a machine of {os.cpu_count()} CPUs with a "
             f"1-minute load average of {load_before[0]:.1f} before and {os.getloadavg()[0]:.1f} after "
             "(other jobs running: the figures are lower bounds). Serial: the local run in one process "
             "(`--workers 1`) on one numba thread, as each worker. `local:N`: a LocalCluster of N "
             "one-thread worker processes, measured after a warm-up pass; its wall time counts the "
             "client connecting and checking the workers, the shards' round trips and the store.",
             "", "| run | wall s | episodes/s | speed-up | shards | warm-up s (max per worker, apart) "
             "| cluster start s | rows = serial |", "|---|---|---|---|---|---|---|---|",
             f"| serial | {serial_s:.1f} | {cell.episodes / serial_s:.2f} | 1.00 | - | - | - | - |"]
    for p in points:
        lines.append(f"| local:{p['workers']} | {p['wall_s']:.1f} | {p['episodes_per_s']:.2f} | "
                     f"{p['speed_up']:.2f} | {p['shards']} | {p['warm_up_s_max']:.1f} | "
                     f"{p['cluster_start_s']:.1f} | {'yes' if p['same_rows_as_serial'] else '**no**'} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out}.json, {out}.md", file=sys.stderr)
    return 0 if all(p["same_rows_as_serial"] for p in points) else 1


if __name__ == "__main__":
    sys.exit(main())
