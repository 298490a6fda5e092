"""The training campaign on a Dask cluster: one task per run, each in a child process.

The cluster, its checked workers and the sending of tasks are :mod:`agents.distributed`'s
(split from it so that each module is one concern; the benchmark is
:mod:`agents.evaluation.distributed`'s).

**Training** (:func:`run_training_distributed`): each run (set, seed) is one task, which runs
``scripts/train.py`` in a child process of the worker (one numba thread, one torch thread,
one BLAS/OpenMP thread; the child gets SIGTERM if its worker dies, as on Ctrl-C, leaving its
folder resumable) in the client's working directory, writing the run folder and its log at
the absolute paths the client gives: the shared-filesystem model, where every worker sees
the client's checkout at the same path (docs/distributed.md).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from agents.distributed import (
    _ROOT,
    NO_WORKER_S,
    WorkerPool,
    _Dispatch,
    _harness_error,
    _task_error,
    _worker_address,
    check_worker,
    close,
    connect,
)

__all__ = [
    "TrainingRun",
    "training_env",
    "train_command",
    "train_task",
    "stop_training",
    "run_training_distributed",
]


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
