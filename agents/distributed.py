"""The benchmark's cells and the training campaign on a Dask cluster (``distributed``).

A **scheduler** (``dask scheduler``) and **workers** (``dask worker ADDRESS --nthreads 1``),
each started by its own command on any machine that reaches the scheduler, and a
**client**, the script (``scripts/benchmark.py --scheduler ADDRESS``,
``scripts/train_all.py --scheduler ADDRESS``), which sends the work, stores what comes back
and is the only process that writes the benchmark's results. ``local:N`` instead of an
address starts a ``LocalCluster`` of N one-thread worker processes on this machine.
docs/distributed.md tells how to start them on several machines.

**Workers are checked** before they get work (:class:`WorkerPool`): each reports its
:func:`environment_fingerprint` (the versions of Python and of the packages that decide an
episode or a training run, and a hash of the project's sources and configs). A worker whose
fingerprint differs from the client's, that cannot import the project, or that runs more
than one thread (the benchmark's agents and envs are cached per process, one episode at a
time) is refused with the reason printed, and no task may run on it: every task is
restricted to the accepted workers. A worker that joins later is checked when it appears.
Each task checks its worker again (:func:`check_worker`), and a shard also checks its
cell's :func:`agents.benchmark.agent_fingerprint` there (a PPO model's files on that
machine), so a mismatch stops the run as a :class:`~agents.benchmark.HarnessError`; it is
never mixed into the results.

**The benchmark** (:func:`run_cells_distributed`): the cells' episodes go out in *shards*, a
seed range of one cell each, which a worker runs with :func:`agents.benchmark.run_chunk`,
the function the local process pool runs, so a seed gives the same row either way. A
shard's size is ``--chunk-size`` episodes, or by default aims at :data:`SHARD_TARGET_S`
seconds of work from the episode times of the cell's (else its agent's) finished shards,
starting at :data:`FIRST_SHARD` episodes. Each finished shard is stored by the client as it
arrives, one CSV per shard under ``CELLS/shards/<cell>/`` (written atomically, as a cell
file is); a client that stops, by an error, a signal or a crash, starts again from the
stored shards and sends only the seeds still missing. When every seed of a cell is in, its
rows are assembled in seed order into ``CELLS/<cell file>`` exactly as the local run stores
them (:func:`agents.benchmark.write_rows`), and its shards are deleted.

**Faults.** A worker that dies while it runs a shard (killed, its machine gone) loses
nothing: the scheduler runs the shard again on another accepted worker, and the client
stores each shard once, when its result arrives. A shard whose workers died more than
Dask's ``distributed.scheduler.allowed-failures`` times (3) in a row, an exception in a
worker outside an agent's episode (the env, the warm-up, the check), or no accepted worker
for :data:`NO_WORKER_S` seconds is a :class:`~agents.benchmark.HarnessError`: the run stops,
the stored shards and cells kept.

**Warm-up.** Before its first shard a worker loads and warms up every agent of the run
(:func:`agents.benchmark.warm_up_agents`, with one numba thread: the compile, or the load of
numba's on-disk cache, and torch's start), once per worker process; its seconds come back
with that shard and are reported per worker, apart from the episodes' own times.

**Training** (:func:`run_training_distributed`): each run (set, seed) is one task, which runs
``scripts/train.py`` in a child process of the worker (one numba thread, one torch thread,
one BLAS/OpenMP thread; the child gets SIGTERM if its worker dies, as on Ctrl-C, leaving its
folder resumable) in the client's working directory, writing the run folder and its log at
the absolute paths the client gives: the shared-filesystem model, where every worker sees
the client's checkout at the same path (docs/distributed.md).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
import math
import os
import platform
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
FINGERPRINT_PACKAGES = ("numpy", "numba", "gymnasium", "stable-baselines3", "torch", "scipy")
"""Packages whose versions must be the same on the client and every worker."""
FINGERPRINT_SOURCES = ("meso_gym", "agents", "configs")
"""The project's folders hashed into the fingerprint: the code and the configs a worker
runs (PPO models are in each cell's own fingerprint)."""
SHARD_TARGET_S = 20.0
"""Seconds of episodes a default-sized shard aims at (episode wall time of the worker)."""
FIRST_SHARD = 10
"""Episodes of a cell's shards until one of its (or its agent's) shards has come back."""
MAX_SHARD = 250
"""The most episodes of a default-sized shard: a lost client or worker re-runs at most this many."""
NO_WORKER_S = 300.0
"""Seconds without any accepted worker after which a run stops (HarnessError)."""
REFRESH_S = 2.0
"""Seconds between the client's looks at the cluster's workers (joins, departures)."""


def _bm():
    """:mod:`agents.benchmark`, imported when first needed: a worker's check (run in its
    event loop) imports only this module, not the simulator."""
    from agents import benchmark

    return benchmark


def _harness_error(message: str) -> Exception:
    return _bm().HarnessError(message)


# ---- the environment fingerprint ------------------------------------------------------------
def _package_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def sources_hash(root: Path = _ROOT) -> str:
    """A short SHA-256 of the project's sources and configs (:data:`FINGERPRINT_SOURCES`):
    their paths relative to the checkout and their bytes, caches left out, so that two
    checkouts of the same commit match on any machine."""
    digest = hashlib.sha256()
    for rel in FINGERPRINT_SOURCES:
        folder = root / rel
        if not folder.exists():
            continue
        for f in sorted(p for p in folder.rglob("*") if p.is_file()):
            if "__pycache__" in f.parts or f.suffix in (".pyc", ".tmp"):
                continue
            digest.update(str(f.relative_to(root)).encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


_FINGERPRINT: dict | None = None


def environment_fingerprint() -> dict:
    """What must be the same on the client and a worker: ``python`` (its version),
    ``packages`` (the version of each of :data:`FINGERPRINT_PACKAGES`) and ``sources``
    (:func:`sources_hash`). The benchmark records it in ``summary.json`` (``env_fingerprint``).

    Computed once per process, when first asked: a worker whose checkout changes on disk
    afterwards still runs (and reports) what it had, and a client of the new sources refuses
    it until it is restarted."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        _FINGERPRINT = {"python": platform.python_version(),
                        "packages": {name: _package_version(name) for name in FINGERPRINT_PACKAGES},
                        "sources": sources_hash()}
    return json.loads(json.dumps(_FINGERPRINT))


def fingerprint_differences(client: dict, worker: dict) -> list[str]:
    """How ``worker``'s fingerprint differs from ``client``'s, in words (empty: the same)."""
    out = []
    if client.get("python") != worker.get("python"):
        out.append(f"Python {worker.get('python')} (the client has {client.get('python')})")
    theirs = worker.get("packages", {})
    for name, version in client.get("packages", {}).items():
        if theirs.get(name) != version:
            out.append(f"{name} {theirs.get(name, 'unknown')} (the client has {version})")
    if client.get("sources") != worker.get("sources"):
        out.append(f"the project's sources differ (hash {worker.get('sources')}, the client's "
                   f"{client.get('sources')}: another commit or local changes)")
    return out


def probe() -> dict:
    """A worker's report to the client's check (run by ``Client.run``): its fingerprint,
    host, process id, Python executable and checkout. A worker that cannot import this
    module cannot even run it: the client reads that as "cannot import the project"."""
    found = importlib.util.find_spec("meso_gym") is not None
    return {"fingerprint": environment_fingerprint(), "host": socket.gethostname(), "pid": os.getpid(),
            "executable": sys.executable, "root": str(_ROOT), "meso_gym": found}


def refusal(client: dict, report: Any, nthreads: int) -> str | None:
    """Why a worker is refused (None: accepted): ``report`` is its :func:`probe` or the
    exception that running it raised there."""
    if isinstance(report, BaseException):
        return (f"cannot import the project ({type(report).__name__}: {report}); install it "
                "on that machine (docs/distributed.md)")
    if not isinstance(report, dict):
        return f"its check returned {report!r}"
    if not report.get("meso_gym"):
        return "cannot import meso_gym; install the project on that machine (docs/distributed.md)"
    diff = fingerprint_differences(client, report["fingerprint"])
    if diff:
        return "its environment differs from the client's: " + "; ".join(diff)
    if nthreads != 1:
        return (f"it runs {nthreads} threads; start it with --nthreads 1 (one episode at a time per "
                "process; --nworkers N for N processes)")
    return None


_CHECKED: dict[str, str | None] = {}
"""Per process: the client fingerprint (as JSON) → how this worker differs (None: not)."""


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def check_worker(expected: dict) -> None:
    """Raise :class:`~agents.benchmark.HarnessError` in a task whose worker's fingerprint
    differs from the client's ``expected`` (computed once per worker process)."""
    key = json.dumps(expected, sort_keys=True)
    if key not in _CHECKED:
        diff = fingerprint_differences(expected, environment_fingerprint())
        _CHECKED[key] = "; ".join(diff) if diff else None
    if _CHECKED[key]:
        raise _harness_error(f"worker {_worker_address()} ({socket.gethostname()}) differs from the "
                             f"client: {_CHECKED[key]}")


def one_thread() -> None:
    """One thread for everything a task computes: numba (whose thread count is per
    thread: this one's, the task's), torch, and the BLAS and OpenMP libraries loaded later."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import numba

    numba.set_num_threads(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


# ---- connecting and checking workers -------------------------------------------------------
def parse_scheduler(address: str) -> int | None:
    """N of ``local:N`` (a ``LocalCluster`` of N workers), or None for a scheduler's address
    (``tcp://host:8786``, ``host:8786``, ``tls://...``).

    :raises ValueError: neither form."""
    m = re.fullmatch(r"local:(\d+)", address)
    if m:
        if int(m.group(1)) < 1:
            raise ValueError(f"--scheduler {address}: a local cluster needs at least 1 worker")
        return int(m.group(1))
    if not re.fullmatch(r"([a-z]+://)?[^\s:/]+:\d+", address):
        raise ValueError(f"--scheduler {address!r}: expected tcp://HOST:PORT (a running `dask "
                         "scheduler`) or local:N")
    return None


def connect(address: str, timeout_s: float = 30.0):
    """``(client, cluster)``: a client of the scheduler at ``address``, or of a new
    ``LocalCluster`` of N one-thread worker processes for ``local:N`` (``cluster`` None for
    an address; closed with the client, :func:`close`).

    :raises HarnessError: the scheduler cannot be reached."""
    from distributed import Client, LocalCluster

    n = parse_scheduler(address)
    if n is not None:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        return Client(cluster), cluster
    try:
        return Client(address, timeout=f"{timeout_s}s"), None
    except (OSError, TimeoutError) as exc:
        raise _harness_error(f"cannot reach the Dask scheduler at {address}: {exc}") from exc


def close(client, cluster) -> None:
    """Close the client and, for ``local:N``, its cluster."""
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


class WorkerPool:
    """The cluster's workers as this client sees them: ``accepted`` (address → its probe),
    ``refusals`` (address → why, for every worker refused during the run), ``lost``
    (accepted workers that left)."""

    def __init__(self, client, log: Callable[[str], None] = print, expected: dict | None = None):
        self.client, self.log = client, log
        self.expected = expected or environment_fingerprint()
        self.accepted: dict[str, dict] = {}
        self.refusals: dict[str, str] = {}
        self.lost: list[str] = []
        self._refused: set[str] = set()

    def _probe(self, addresses: list[str]) -> dict[str, Any]:
        try:
            return self.client.run(probe, workers=addresses, on_error="return")
        except Exception:  # noqa: BLE001  (one of them went away meanwhile: ask each alone)
            out = {}
            for addr in addresses:
                try:
                    out.update(self.client.run(probe, workers=[addr], on_error="return"))
                except Exception as exc:  # noqa: BLE001
                    out[addr] = exc
            return out

    def refresh(self) -> bool:
        """Look at the cluster: check the workers not seen before, forget those gone.
        Returns whether the accepted workers changed."""
        try:
            nthreads = self.client.nthreads()
        except Exception as exc:  # noqa: BLE001  (the scheduler stopped, or the network to it)
            raise _harness_error(f"lost the Dask scheduler {self.client.scheduler.address}: {exc!r}") from exc
        changed = False
        for addr in [a for a in self.accepted if a not in nthreads]:
            del self.accepted[addr]
            self.lost.append(addr)
            changed = True
            self.log(f"worker {addr} left the cluster; its shards run again on the other workers")
        self._refused &= set(nthreads)
        new = sorted(a for a in nthreads if a not in self.accepted and a not in self._refused)
        if not new:
            return changed
        reports = self._probe(new)
        for addr in new:
            if addr not in reports:
                continue  # gone meanwhile
            reason = refusal(self.expected, reports[addr], nthreads[addr])
            if reason is None:
                self.accepted[addr] = reports[addr]
                changed = True
            else:
                self._refused.add(addr)
                self.refusals[addr] = reason
                self.log(f"error: worker {addr} refused: {reason}")
        return changed

    def wait(self, timeout_s: float) -> None:
        """Wait until a worker is connected (at most ``timeout_s``), then check them all.

        :raises HarnessError: no worker connected, or every one refused."""
        deadline = time.monotonic() + timeout_s
        while not self.client.nthreads():
            if time.monotonic() > deadline:
                raise _harness_error(f"no Dask worker connected to the scheduler within {timeout_s:.0f} s "
                                     "(start them with `dask worker ADDRESS --nthreads 1`)")
            time.sleep(0.5)
        self.refresh()
        if not self.accepted:
            raise _harness_error("no usable Dask worker: every worker was refused ("
                                 + "; ".join(f"{a}: {r}" for a, r in self.refusals.items()) + ")")
        self.log(f"{len(self.accepted)} worker(s) accepted on "
                 f"{len({p['host'] for p in self.accepted.values()})} host(s)"
                 + (f", {len(self.refusals)} refused" if self.refusals else ""))


class _Dispatch:
    """Tasks on the accepted workers only (each restricted to them when sent), sent again
    when every worker one may run on is gone and other accepted workers joined; polled."""

    def __init__(self, client, pool: WorkerPool, no_worker_s: float = NO_WORKER_S):
        self.client, self.pool, self.no_worker_s = client, pool, no_worker_s
        self.inflight: dict[Any, tuple] = {}  # future → (fn, args, item, workers, priority)
        self._refreshed = time.monotonic()
        self._no_worker_since: float | None = None

    def submit(self, fn: Callable, args: tuple, item: Any, priority: int = 0) -> None:
        workers = frozenset(self.pool.accepted)
        future = self.client.submit(fn, *args, key=f"{fn.__name__}-{uuid.uuid4().hex}",
                                    workers=sorted(workers), allow_other_workers=False, pure=False,
                                    retries=0, priority=priority)
        self.inflight[future] = (fn, args, item, workers, priority)

    def _look(self) -> None:
        if self.pool.refresh():
            for future, (fn, args, item, workers, priority) in list(self.inflight.items()):
                if not future.done() and not (workers & set(self.pool.accepted)) and self.pool.accepted:
                    future.cancel()  # it waits for workers that are all gone: send it to the others
                    del self.inflight[future]
                    self.submit(fn, args, item, priority)
        if self.pool.accepted:
            self._no_worker_since = None
        else:
            self._no_worker_since = self._no_worker_since or time.monotonic()
            if time.monotonic() - self._no_worker_since > self.no_worker_s:
                raise _harness_error(
                    f"no usable Dask worker for {self.no_worker_s:.0f} s (lost: {', '.join(self.pool.lost)}"
                    + (f"; refused: {', '.join(self.pool.refusals)}" if self.pool.refusals else "") + ")")

    def finished(self) -> list[tuple[Any, Any]]:
        """``(item, future)`` of the tasks done since the last call; waits until one is."""
        while True:
            done = [f for f in self.inflight if f.done()]
            if done:
                return [(self.inflight.pop(f)[2], f) for f in done]
            if time.monotonic() - self._refreshed > REFRESH_S:
                self._refreshed = time.monotonic()
                self._look()
            time.sleep(0.05)

    def cancel(self) -> None:
        futures = list(self.inflight)
        self.inflight.clear()
        if futures:
            try:
                self.client.cancel(futures, force=True)
            except Exception:  # noqa: BLE001  (the scheduler is gone: nothing left to cancel)
                pass


def _task_error(future, where: str) -> Exception:
    """The HarnessError a failed task stands for, its exception (with the worker's
    traceback) chained as the cause."""
    from distributed import KilledWorker

    bm = _bm()
    if future.status == "cancelled":
        return bm.HarnessError(f"{where}: the scheduler dropped the task (restarted or lost?)")
    try:
        future.result(timeout=30)
    except KilledWorker as exc:
        err, cause = bm.HarnessError(f"{where}: every worker that ran it died ({exc}); out of memory?"), exc
    except bm.HarnessError as exc:
        err, cause = bm.HarnessError(f"{where}: {exc}"), exc
    except Exception as exc:  # noqa: BLE001  (a worker's error outside any episode)
        err, cause = bm.HarnessError(f"{where}: {exc!r}"), exc
    else:
        return bm.HarnessError(f"{where}: the task ended as {future.status!r} without an exception")
    err.__cause__ = cause
    return err


# ---- the benchmark's shards ----------------------------------------------------------------
_WARMED: set[str] = set()
"""Per worker process: the agents warmed up (:func:`run_shard`)."""
_AGENT_PRINTS: dict[str, str] = {}
"""Per worker process: :func:`agents.benchmark.agent_fingerprint` by spec."""


def run_shard(cell, seeds: Sequence[int], expected: dict, warm_cells: Sequence) -> dict:
    """The task of one shard on a worker: check the worker (:func:`check_worker`) and the
    cell's agent fingerprint there, warm up the run's agents the first time
    (``warm_cells``: one cell per agent), then :func:`agents.benchmark.run_chunk`, with one
    thread. Returns ``rows``, ``worker``, ``host``, ``warm_up_s`` (0 after the first
    shard) and ``run_s`` (the episodes' wall time)."""
    bm = _bm()
    check_worker(expected)
    if cell.fingerprint:
        if cell.agent not in _AGENT_PRINTS:
            _AGENT_PRINTS[cell.agent] = bm.agent_fingerprint(cell.agent)
        if _AGENT_PRINTS[cell.agent] != cell.fingerprint:
            raise bm.HarnessError(f"worker {_worker_address()}: agent {cell.agent!r} differs from the "
                                  f"client's (fingerprint {_AGENT_PRINTS[cell.agent]}, the client's "
                                  f"{cell.fingerprint}: other model files on that machine?)")
    one_thread()
    warm_up_s = 0.0
    todo = [c for c in warm_cells if c.agent not in _WARMED]
    if todo:
        warm_up_s = bm.warm_up_agents(todo, log=lambda message: None, threads=1)
        _WARMED.update(c.agent for c in todo)
        one_thread()  # torch, loaded by a PPO agent's warm-up
    t0 = time.perf_counter()
    rows = bm.run_chunk(cell, list(seeds))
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
    bm = _bm()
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
            rows = bm.read_cell(path)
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
        bm = _bm()
        if [r["seed"] for r in rows] != list(seeds):
            raise bm.HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: a worker returned "
                                  f"the rows of seeds {[r['seed'] for r in rows][:5]}... for {seeds[0]}-"
                                  f"{seeds[-1]}")
        try:
            bm.write_rows(shard_path(cell, self.cells_dir, seeds), rows)
        except OSError as exc:
            raise bm.HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: storing its shard "
                                  f"in {self.cells_dir} failed: {exc!r}") from exc
        self.stored[cell][seeds[0]] = rows
        self._learn(cell, rows)
        return self.complete(cell)

    def complete(self, cell) -> bool:
        return sum(len(rows) for rows in self.stored[cell].values()) == cell.episodes

    def assemble(self, cell) -> list[dict]:
        """Write the cell's file from its shards, in seed order, as the local run writes
        it, and read it back as a resumed run would; delete the shards."""
        bm = _bm()
        rows = sorted((r for rows in self.stored[cell].values() for r in rows), key=lambda r: r["seed"])
        try:
            bm.write_rows(self.cells_dir / cell.filename,
                          [{k: r[k] for k in bm.EPISODE_FIELDS} for r in rows])
            stored = bm.stored_rows(cell, self.cells_dir)
        except OSError as exc:
            raise bm.HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: storing it in "
                                  f"{self.cells_dir} failed: {exc!r}") from exc
        if stored is None:
            raise bm.HarnessError(f"cell {cell.agent} / {cell.test_set} / {cell.init}: its assembled file "
                                  "does not hold exactly its seeds")
        shutil.rmtree(shard_dir(cell, self.cells_dir), ignore_errors=True)
        del self.stored[cell]
        return stored


def run_cells_distributed(cells: Sequence, cells_dir: Path, scheduler: str, chunk_size: int | None = None,
                          progress: bool = True, log: Callable[[str], None] = print, desc: str = "benchmark",
                          info: dict | None = None, wait_workers_s: float = 60.0,
                          no_worker_s: float = NO_WORKER_S) -> dict:
    """Rows of every cell, as :func:`agents.benchmark.run_cells` returns them: stored cells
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

    bm = _bm()
    cells_dir = Path(cells_dir)
    info = {} if info is None else info
    results: dict = {}
    pending = []
    for cell in cells:
        rows = bm.stored_rows(cell, cells_dir)
        if rows is None:
            pending.append(cell)
        else:
            results[cell] = rows
            shutil.rmtree(shard_dir(cell, cells_dir), ignore_errors=True)  # left by a stop after the cell
    if results:
        log(f"{len(results)} of {len(cells)} cells already stored in {cells_dir}, skipped")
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
                    w = workers.setdefault(out["worker"], {"host": out["host"], "shards": 0, "episodes": 0,
                                                           "warm_up_s": 0.0, "busy_s": 0.0})
                    w["shards"] += 1
                    w["episodes"] += len(seeds)
                    w["warm_up_s"] = round(w["warm_up_s"] + out["warm_up_s"], 3)
                    w["busy_s"] = round(w["busy_s"] + out["run_s"], 3)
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


# ---- the training campaign ---------------------------------------------------------------------
@dataclass(frozen=True)
class TrainingRun:
    """One run of a campaign as a task: ``scripts/train.py CONFIG --seed SEED --out OUT`` in
    the working directory ``root``, its output appended to ``log`` (``root``, ``out`` and
    ``log`` absolute: the same paths on the client and every worker, a shared filesystem)."""

    name: str
    """``<set>:<seed>``, for messages."""
    config: str
    """The training config, relative to ``root`` (``configs/ppo/<set>.yaml``)."""
    seed: int
    out: str
    log: str
    root: str


_CHILDREN: dict[str, subprocess.Popen] = {}
"""Per worker process: the training runs' child processes, by run folder."""


def training_env(env: dict | None = None) -> dict[str, str]:
    """The environment of a training task's child: one numba thread (its push step), one
    OpenMP/MKL/OpenBLAS thread (torch's default intra-op threads, the BLAS libraries), the
    configs' own ``torch_threads`` being 1."""
    env = dict(os.environ if env is None else env)
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = "1"
    return env


def _die_with_worker() -> None:
    """In the child, before it runs: SIGTERM when the worker (the thread that started it)
    dies, so a killed worker leaves no run training on its own (Linux's ``PR_SET_PDEATHSIG``)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)


def train_command(run: TrainingRun, script: Path | None = None) -> list[str]:
    """The child's command: resumed (``--resume``) when its run folder holds anything."""
    out = Path(run.out)
    cmd = [sys.executable, str(script or _ROOT / "scripts" / "train.py"), run.config, "--seed", str(run.seed),
           "--out", str(out), "--no-progress"]
    if out.is_dir() and any(out.iterdir()):
        cmd.append("--resume")  # from its checkpoint, or afresh if it stopped before one
    return cmd


def train_task(run: TrainingRun, expected: dict) -> dict:
    """The task of one training run on a worker: check the worker, then (unless the run has
    a ``summary.json`` already) train it in a child process (:func:`training_env`, started
    in ``run.root``), waiting for it. Returns ``returncode`` (None: finished before),
    ``resumed``, ``worker``, ``host``, ``wall_s``."""
    check_worker(expected)
    t0 = time.perf_counter()
    base = {"worker": _worker_address(), "host": socket.gethostname()}
    if not Path(run.root).is_dir():
        raise _harness_error(f"run {run.name}: the client's working directory {run.root} does not exist on "
                             f"{socket.gethostname()}; the workers must see it at the same path (a shared "
                             "filesystem, docs/distributed.md)")
    out = Path(run.out)
    if (out / "summary.json").is_file():
        return {**base, "returncode": None, "resumed": False, "wall_s": 0.0}
    cmd = train_command(run)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(run.log, "a") as log:
        proc = subprocess.Popen(cmd, cwd=run.root, stdout=log, stderr=subprocess.STDOUT, env=training_env(),
                                preexec_fn=_die_with_worker)
    _CHILDREN[run.out] = proc
    try:
        returncode = proc.wait()
    finally:
        _CHILDREN.pop(run.out, None)
    return {**base, "returncode": returncode, "resumed": "--resume" in cmd,
            "wall_s": time.perf_counter() - t0}


def stop_training(outs: Sequence[str]) -> list[str]:
    """Send SIGTERM (a clean stop, resumable) to this worker's training children of the run
    folders ``outs`` (run by ``Client.run`` when the client is interrupted); returns those
    signalled."""
    stopped = []
    for out in outs:
        proc = _CHILDREN.get(out)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            stopped.append(out)
    return stopped


def run_training_distributed(runs: Sequence[TrainingRun], scheduler: str, log: Callable[[str], None] = print,
                             progress: bool = True, wait_workers_s: float = 60.0,
                             no_worker_s: float = NO_WORKER_S) -> dict[str, dict]:
    """Train ``runs`` on the Dask cluster at ``scheduler``, one task each, the first runs
    first; returns each run's :func:`train_task` result by name. Ctrl-C (or SIGTERM) stops
    the runs under way (each resumable) and cancels the others.

    :raises HarnessError: the scheduler, a worker or a check failed."""
    from tqdm import tqdm

    client, cluster = connect(scheduler)
    pool = WorkerPool(client, log)
    dispatch = _Dispatch(client, pool, no_worker_s)
    results: dict[str, dict] = {}
    bar = None
    try:
        pool.wait(wait_workers_s)
        for i, run in enumerate(runs):
            dispatch.submit(train_task, (run, pool.expected), run, priority=len(runs) - i)
        bar = tqdm(total=len(runs), unit="run", disable=not progress)
        while dispatch.inflight:
            for run, future in dispatch.finished():
                if future.status != "finished":
                    raise _task_error(future, f"run {run.name}")
                results[run.name] = future.result()
                future.release()
                bar.update(1)
                failed = sum(1 for r in results.values() if r["returncode"] not in (0, None))
                bar.set_postfix(last=run.name, failed=failed)
    except BaseException:
        outs = [item.out for _, _, item, _, _ in dispatch.inflight.values()]
        dispatch.cancel()
        try:
            client.run(stop_training, outs, on_error="ignore")
        except Exception:  # noqa: BLE001  (the scheduler is gone: so are its tasks' workers' orders)
            pass
        raise
    finally:
        if bar is not None:
            bar.close()
        close(client, cluster)
    return results
