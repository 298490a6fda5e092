"""The benchmark's cells on a Dask cluster: shards of seeds, stored as they come back.

The cluster, its checked workers and the sending of tasks are :mod:`agents.distributed`'s
(split from it so that each module is one concern; the training campaign is
:mod:`agents.training.distributed`'s).

**The benchmark** (:func:`run_cells_distributed`): the cells' episodes go out in *shards*, a
seed range of one cell each, which a worker runs with :func:`agents.evaluation.runner.run_chunk`,
the function the local process pool runs, so a seed gives the same row either way. A
shard's size is ``--chunk-size`` episodes, or by default aims at :data:`SHARD_TARGET_S`
seconds of work from the episode times of the cell's (else its agent's) finished shards,
starting at :data:`FIRST_SHARD` episodes. Each finished shard is stored by the client as it
arrives, one CSV per shard under ``CELLS/shards/<cell>/`` (written atomically, as a cell
file is); a client that stops, by an error, a signal or a crash, starts again from the
stored shards and sends only the seeds still missing. When every seed of a cell is in, its
rows are assembled in seed order into ``CELLS/<cell file>`` exactly as the local run stores
them (:func:`agents.evaluation.runner.write_rows`), and its shards are deleted.

**Faults.** A worker that dies while it runs a shard (killed, its machine gone) loses
nothing: the scheduler runs the shard again on another accepted worker, and the client
stores each shard once, when its result arrives. A shard whose workers died more than
Dask's ``distributed.scheduler.allowed-failures`` times (3) in a row, an exception in a
worker outside an agent's episode (the env, the warm-up, the check), or no accepted worker
for :data:`agents.distributed.NO_WORKER_S` seconds is a
:class:`~agents.evaluation.episodes.HarnessError`: the run stops, the stored shards and cells kept.

**Warm-up.** Before its first shard a worker loads and warms up every agent of the run
(:func:`agents.evaluation.runner.warm_up_agents`, with one numba thread: the compile, or the load of
numba's on-disk cache, and torch's start), once per worker process; its seconds come back
with that shard and are reported per worker, apart from the episodes' own times.
"""

from __future__ import annotations

import math
import re
import shutil
import socket
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agents.distributed import (
    NO_WORKER_S,
    WorkerPool,
    _Dispatch,
    _task_error,
    _worker_address,
    check_worker,
    close,
    connect,
    environment_fingerprint,
    one_thread,
)

__all__ = [
    "SHARD_TARGET_S",
    "FIRST_SHARD",
    "MAX_SHARD",
    "run_shard",
    "shard_dir",
    "shard_path",
    "stored_shards",
    "run_cells_distributed",
]

SHARD_TARGET_S = 20.0
"""Seconds of episodes a default-sized shard aims at (episode wall time of the worker)."""
FIRST_SHARD = 10
"""Episodes of a cell's shards until one of its (or its agent's) shards has come back."""
MAX_SHARD = 250
"""The most episodes of a default-sized shard: a lost client or worker re-runs at most this many."""

_WARMED: set[str] = set()
"""Per worker process: the agents warmed up (:func:`run_shard`)."""
_AGENT_PRINTS: dict[str, str] = {}
"""Per worker process: :func:`agents.evaluation.runner.agent_fingerprint` by spec."""


def run_shard(cell, seeds: Sequence[int], expected: dict, warm_cells: Sequence) -> dict:
    """The task of one shard on a worker: check the worker (:func:`check_worker`) and the
    cell's agent fingerprint there, warm up the run's agents the first time
    (``warm_cells``: one cell per agent), then :func:`agents.evaluation.runner.run_chunk`, with one
    thread. Returns ``rows``, ``worker``, ``host``, ``warm_up_s`` (0 after the first
    shard) and ``run_s`` (the episodes' wall time)."""
    from agents.evaluation.episodes import HarnessError
    from agents.evaluation.runner import agent_fingerprint, run_chunk, warm_up_agents
    check_worker(expected)
    if cell.fingerprint:
        if cell.agent not in _AGENT_PRINTS:
            _AGENT_PRINTS[cell.agent] = agent_fingerprint(cell.agent)
        if _AGENT_PRINTS[cell.agent] != cell.fingerprint:
            raise HarnessError(f"worker {_worker_address()}: agent {cell.agent!r} differs from the "
                               f"client's (fingerprint {_AGENT_PRINTS[cell.agent]}, the client's "
                               f"{cell.fingerprint}: other model files on that machine?)")
    one_thread()
    warm_up_s = 0.0
    todo = [c for c in warm_cells if c.agent not in _WARMED]
    if todo:
        warm_up_s = warm_up_agents(todo, log=lambda message: None, threads=1)
        _WARMED.update(c.agent for c in todo)
        one_thread()  # torch, loaded by a PPO agent's warm-up
    t0 = time.perf_counter()
    rows = run_chunk(cell, list(seeds))
    return {"rows": rows, "worker": _worker_address(), "host": socket.gethostname(),
            "warm_up_s": warm_up_s, "run_s": time.perf_counter() - t0}


def shard_dir(cell, cells_dir: Path) -> Path:
    """Where a cell's shards are stored: ``CELLS/shards/<cell file without .csv>/``."""
    return Path(cells_dir) / "shards" / Path(cell.filename).stem


def shard_path(cell, cells_dir: Path, seeds: Sequence[int]) -> Path:
    """A shard's file: ``s<first seed>_n<episodes>.csv`` in :func:`shard_dir`."""
    return shard_dir(cell, cells_dir) / f"s{seeds[0]}_n{len(seeds)}.csv"


_SHARD_NAME = re.compile(r"s(\d+)_n(\d+)\.csv")


def stored_shards(cell, cells_dir: Path) -> dict[int, list[dict]]:
    """The stored shards of ``cell`` by first seed, each one that holds exactly the seeds its
    name says, of this cell, not overlapping one before it (others are left out: their
    seeds run again)."""
    from agents.evaluation.runner import read_cell
    folder = shard_dir(cell, cells_dir)
    if not folder.is_dir():
        return {}
    found = []
    for path in folder.iterdir():
        m = _SHARD_NAME.fullmatch(path.name)
        if m:
            found.append((int(m.group(1)), int(m.group(2)), path))
    out: dict[int, list[dict]] = {}
    taken: set[int] = set()
    seeds = set(cell.seeds)
    for first, n, path in sorted(found):
        span = range(first, first + n)
        try:
            rows = read_cell(path)
        except (OSError, ValueError, KeyError):
            continue
        if (n < 1 or [r["seed"] for r in rows] != list(span) or not seeds.issuperset(span)
                or taken.intersection(span)
                or any((r["agent"], r["test_set"], r["init"]) != (cell.agent, cell.test_set, cell.init)
                       for r in rows)):
            continue
        out[first] = rows
        taken.update(span)
    return out


class _Shards:
    """The seeds still to run, cell by cell, and the size of the next shard of each."""

    def __init__(self, cells: Sequence, cells_dir: Path, size: int | None):
        self.cells_dir, self.size = Path(cells_dir), size
        self.stored: dict[Any, dict[int, list[dict]]] = {}
        self.todo: dict[Any, list[int]] = {}
        self.cost: dict[Any, list[float]] = {}  # (agent, test_set, init) or agent → [seconds, episodes]
        for cell in cells:
            self.stored[cell] = stored_shards(cell, self.cells_dir)
            have = {r["seed"] for rows in self.stored[cell].values() for r in rows}
            self.todo[cell] = [s for s in cell.seeds if s not in have]
            for rows in self.stored[cell].values():
                self._learn(cell, rows)

    def _learn(self, cell, rows: Sequence[dict]) -> None:
        seconds = sum(float(r["episode_s"]) for r in rows)
        for key in ((cell.agent, cell.test_set, cell.init), cell.agent):
            total = self.cost.setdefault(key, [0.0, 0])
            total[0] += seconds
            total[1] += len(rows)

    def shard_size(self, cell, workers: int = 1) -> int:
        """``--chunk-size``, or :data:`SHARD_TARGET_S` seconds at the cell's (else its agent's)
        mean episode time so far (:data:`FIRST_SHARD` episodes before any), at most
        :data:`MAX_SHARD` and at most half of each worker's share of the episodes left (a
        small run still keeps every worker busy)."""
        if self.size:
            return self.size
        share = math.ceil(sum(len(t) for t in self.todo.values()) / (2 * max(workers, 1)))
        size = FIRST_SHARD
        for key in ((cell.agent, cell.test_set, cell.init), cell.agent):
            seconds, n = self.cost.get(key, (0.0, 0))
            if n:
                size = math.floor(SHARD_TARGET_S * n / max(seconds, 1e-6))
                break
        return max(1, min(size, MAX_SHARD, share))

    def next(self, workers: int = 1):
        """``(cell, seeds)`` of the next shard (consecutive seeds of the first cell with any
        left) for a cluster of ``workers``, or None."""
        for cell, todo in self.todo.items():
            if todo:
                size, start = self.shard_size(cell, workers), todo[0]
                n = 1
                while n < min(size, len(todo)) and todo[n] == start + n:
                    n += 1
                seeds, self.todo[cell] = todo[:n], todo[n:]
                return cell, seeds
        return None

    def store(self, cell, seeds: Sequence[int], rows: list[dict]) -> bool:
        """Store a shard's rows (its file written atomically); returns whether every seed of
        the cell is now stored."""
        from agents.evaluation.episodes import HarnessError
        from agents.evaluation.runner import write_rows
        if [r["seed"] for r in rows] != list(seeds):
            raise HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: a worker returned "
                               f"the rows of seeds {[r['seed'] for r in rows][:5]}... for {seeds[0]}-"
                               f"{seeds[-1]}")
        try:
            write_rows(shard_path(cell, self.cells_dir, seeds), rows)
        except OSError as exc:
            raise HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: storing its shard "
                               f"in {self.cells_dir} failed: {exc!r}") from exc
        self.stored[cell][seeds[0]] = rows
        self._learn(cell, rows)
        return self.complete(cell)

    def complete(self, cell) -> bool:
        return sum(len(rows) for rows in self.stored[cell].values()) == cell.episodes

    def assemble(self, cell) -> list[dict]:
        """Write the cell's file from its shards, in seed order, as the local run writes
        it, and read it back as a resumed run would; delete the shards."""
        from agents.evaluation.episodes import EPISODE_FIELDS, HarnessError
        from agents.evaluation.runner import stored_rows, write_rows
        rows = sorted((r for rows in self.stored[cell].values() for r in rows), key=lambda r: r["seed"])
        try:
            write_rows(self.cells_dir / cell.filename,
                       [{k: r[k] for k in EPISODE_FIELDS} for r in rows])
            stored = stored_rows(cell, self.cells_dir)
        except OSError as exc:
            raise HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: storing it in "
                               f"{self.cells_dir} failed: {exc!r}") from exc
        if stored is None:
            raise HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: its assembled file "
                               "does not hold exactly its seeds")
        shutil.rmtree(shard_dir(cell, self.cells_dir), ignore_errors=True)
        del self.stored[cell]
        return stored


def _stored_cells(cells: Sequence, cells_dir: Path, log: Callable[[str], None]) -> tuple[dict, list]:
    """The rows of the cells already stored in ``cells_dir`` (by cell) and the other cells,
    to run; a stored cell's shards, left by a stop after the cell, are deleted."""
    from agents.evaluation.runner import split_stored
    results, pending = split_stored(cells, cells_dir)
    for cell in results:
        shutil.rmtree(shard_dir(cell, cells_dir), ignore_errors=True)  # left by a stop after the cell
    if results:
        log(f"{len(results)} of {len(cells)} cells already stored in {cells_dir}, skipped")
    return results, pending


def _count_shard(workers: dict[str, dict], out: dict, episodes: int) -> None:
    """Count a finished shard (:func:`run_shard`'s ``out``) in its worker's entry of the
    report's ``workers``."""
    w = workers.setdefault(out["worker"], {"host": out["host"], "shards": 0, "episodes": 0,
                                           "warm_up_s": 0.0, "busy_s": 0.0})
    w["shards"] += 1
    w["episodes"] += episodes
    w["warm_up_s"] = round(w["warm_up_s"] + out["warm_up_s"], 3)
    w["busy_s"] = round(w["busy_s"] + out["run_s"], 3)


def run_cells_distributed(cells: Sequence, cells_dir: Path, scheduler: str, chunk_size: int | None = None,
                          progress: bool = True, log: Callable[[str], None] = print, desc: str = "benchmark",
                          info: dict | None = None, wait_workers_s: float = 60.0,
                          no_worker_s: float = NO_WORKER_S) -> dict:
    """Rows of every cell, as :func:`agents.evaluation.runner.run_cells` returns them: stored cells
    read back, the others run in shards on the Dask cluster at ``scheduler`` (an address,
    or ``local:N``) and stored (module docstring).

    :param chunk_size: episodes per shard (default: about :data:`SHARD_TARGET_S` seconds each).
    :param info: filled with what the run's report says of the cluster: ``scheduler``,
        ``workers`` (address → host, shards, episodes, ``warm_up_s``, ``busy_s``), ``refused``
        (address → why), ``lost``, ``shards_run``, ``shards_resumed``, ``warm_up_s``
        (the sum over workers), ``env_fingerprint``.
    :raises HarnessError: the scheduler, a worker, a check or the store failed (module docstring).
    """
    from tqdm import tqdm

    cells_dir = Path(cells_dir)
    info = {} if info is None else info
    results, pending = _stored_cells(cells, cells_dir, log)
    expected = environment_fingerprint()
    workers: dict[str, dict] = {}
    info.update(scheduler=scheduler, workers=workers, refused={}, lost=[], shards_run=0, shards_resumed=0,
                warm_up_s=0.0, env_fingerprint=expected)
    shards = _Shards(pending, cells_dir, chunk_size)
    info["shards_resumed"] = sum(len(s) for s in shards.stored.values())
    if info["shards_resumed"]:
        log(f"{info['shards_resumed']} shard(s) of {sum(bool(s) for s in shards.stored.values())} cell(s) "
            f"already stored in {cells_dir / 'shards'}, skipped")
    for cell in [c for c in pending if shards.complete(c)]:
        results[cell] = shards.assemble(cell)
    remaining = sum(len(t) for t in shards.todo.values())
    if remaining:
        client, cluster = connect(scheduler)
        pool = WorkerPool(client, log, expected)
        dispatch = _Dispatch(client, pool, no_worker_s)
        bar = None
        try:
            pool.wait(wait_workers_s)
            warm_cells = list({c.agent: c for c in pending}.values())
            bar = tqdm(total=remaining, desc=f"{desc}: {len(pending)} cells on {scheduler}", unit="ep",
                       disable=not progress, smoothing=0.05)
            while True:
                while len(dispatch.inflight) < max(2, 2 * len(pool.accepted)):
                    shard = shards.next(len(pool.accepted))
                    if shard is None:
                        break
                    dispatch.submit(run_shard, (*shard, expected, warm_cells), shard)
                if not dispatch.inflight:
                    break
                for (cell, seeds), future in dispatch.finished():
                    where = f"cell {cell.agent} / {cell.test_set} / {cell.init}, seeds {seeds[0]}-{seeds[-1]}"
                    if future.status != "finished":
                        raise _task_error(future, where)
                    out = future.result()
                    future.release()
                    _count_shard(workers, out, len(seeds))
                    info["shards_run"] += 1
                    if shards.store(cell, seeds, out["rows"]):
                        results[cell] = shards.assemble(cell)
                    bar.update(len(seeds))
            pool.refresh()  # the workers lost since the last look, for the report
        except BaseException:
            stored = sum(len(s) for s in shards.stored.values())
            dispatch.cancel()
            log(f"stopped: {stored} shard(s) of unfinished cells are stored in {cells_dir / 'shards'} "
                "(the same command goes on from them)")
            raise
        finally:
            info.update(refused=dict(pool.refusals), lost=list(pool.lost),
                        warm_up_s=round(sum(w["warm_up_s"] for w in workers.values()), 3))
            if bar is not None:
                bar.close()
            close(client, cluster)
    return {cell: results[cell] for cell in cells}
