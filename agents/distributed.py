"""The Dask cluster (``distributed``) of the benchmark and the training campaign: its workers.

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
cell's :func:`agents.evaluation.runner.agent_fingerprint` there (a PPO model's files on that
machine), so a mismatch stops the run as a :class:`~agents.evaluation.episodes.HarnessError`; it is
never mixed into the results.

**The work** goes through :class:`WorkerPool` and :class:`_Dispatch` from the modules on
top of this one: the benchmark's shards (:mod:`agents.evaluation.distributed`) and the
training campaign's runs (:mod:`agents.training.distributed`), each task a function of its
module (Dask pickles it by name). Either stops with a :class:`~agents.evaluation.episodes.HarnessError`
when no accepted worker is left for :data:`NO_WORKER_S` seconds.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
import os
import platform
import re
import socket
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "FINGERPRINT_PACKAGES", "FINGERPRINT_SOURCES", "NO_WORKER_S", "REFRESH_S", "sources_hash",
    "environment_fingerprint", "fingerprint_differences", "probe", "refusal", "check_worker",
    "one_thread", "parse_scheduler", "connect", "close", "WorkerPool"
]

_ROOT = Path(__file__).resolve().parent.parent
FINGERPRINT_PACKAGES = ("numpy", "numba", "gymnasium", "stable-baselines3", "torch", "scipy")
"""Packages whose versions must be the same on the client and every worker."""
FINGERPRINT_SOURCES = ("meso_gym", "agents", "configs")
"""The project's folders hashed into the fingerprint: the code and the configs a worker
runs (PPO models are in each cell's own fingerprint)."""
NO_WORKER_S = 300.0
"""Seconds without any accepted worker after which a run stops (HarnessError)."""
REFRESH_S = 2.0
"""Seconds between the client's looks at the cluster's workers (joins, departures)."""


def _harness_error_type() -> type[Exception]:
    """:class:`agents.evaluation.episodes.HarnessError`, imported when first needed: a
    worker's check (run in its event loop) imports only this module, not the simulator."""
    from agents.evaluation.episodes import HarnessError

    return HarnessError


def _harness_error(message: str) -> Exception:
    return _harness_error_type()(message)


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
    """Raise :class:`~agents.evaluation.episodes.HarnessError` in a task whose worker's fingerprint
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

    HarnessError = _harness_error_type()
    if future.status == "cancelled":
        return HarnessError(f"{where}: the scheduler dropped the task (restarted or lost?)")
    try:
        future.result(timeout=30)
    except KilledWorker as exc:
        err, cause = HarnessError(f"{where}: every worker that ran it died ({exc}); out of memory?"), exc
    except HarnessError as exc:
        err, cause = HarnessError(f"{where}: {exc}"), exc
    except Exception as exc:  # noqa: BLE001  (a worker's error outside any episode)
        err, cause = HarnessError(f"{where}: {exc!r}"), exc
    else:
        return HarnessError(f"{where}: the task ended as {future.status!r} without an exception")
    err.__cause__ = cause
    return err
