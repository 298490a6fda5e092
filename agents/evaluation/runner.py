"""Cells and their runner: :class:`Cell`, what decides its episodes
(:func:`agent_fingerprint`), the worker processes, warm-up, the per-cell store under
``DIR/cells/`` and :func:`run_cells`, which resumes from it."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import gzip
import hashlib
import math
import multiprocessing
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.episodes import (
    _INT_FIELDS,
    _STR_FIELDS,
    DEFAULT_ENV_ID,
    ENV_IDS,
    EPISODE_FIELDS,
    HarnessError,
    check_inits,
    check_test_sets,
    make_env,
    run_episode,
)
from agents.registry import PPO_KINDS, load_agent, model_files, parse_spec
from agents.signals import clear_stop, reraise_interrupt, stop_requested

__all__ = [
    "Cell", "agent_fingerprint", "make_cells", "threads_per_worker", "share_cores", "warm_up",
    "prepare", "run_chunk", "warm_up_agents", "read_cell", "write_rows", "stored_rows", "split_stored",
    "chunk_seeds",
    "run_cells", "run_cells_for_script"
]


# ---- cells ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One agent on one test set and initial region, episodes ``seed_start … + episodes − 1``."""

    agent: str
    test_set: str
    init: str
    episodes: int
    seed_start: int
    fingerprint: str = ""
    """:func:`agent_fingerprint` of the agent and the env when the cell was made ("": none)."""
    env_id: str = DEFAULT_ENV_ID
    """The env the episodes run on (:data:`ENV_IDS`)."""

    @property
    def seeds(self) -> range:
        return range(self.seed_start, self.seed_start + self.episodes)

    def env_key(self) -> tuple:
        """What decides this cell's env: cells with the same key share one env per process."""
        return (self.env_id, self.test_set, self.init)

    def make_env(self) -> gym.Env:
        """The env this cell's episodes run on (:func:`make_env`); a cell of another kind
        (a robustness sweep's value) builds its own."""
        return make_env(self.test_set, self.init, self.env_id)

    @property
    def filename(self) -> str:
        """The cell's file under ``DIR/cells/``; it names the fingerprint, so a cell stored
        by other code or other models is not taken for this one."""
        tag = f"__f{self.fingerprint}" if self.fingerprint else ""
        agent = re.sub(r"[^A-Za-z0-9_.-]+", "-", self.agent).strip("-.")  # a run folder's path too
        if agent != self.agent.replace(":", "-"):
            agent += "-" + hashlib.sha256(self.agent.encode()).hexdigest()[:8]
        version = self.env_id.rsplit("-", 1)[-1]
        return (f"{agent}__{self.test_set}__{self.init}__{version}"
                f"__s{self.seed_start}_n{self.episodes}{tag}.csv")


_ROOT = Path(__file__).resolve().parents[2]
_ENV_SOURCES = ("meso_gym/envs", "meso_gym/physics", "meso_gym/backends", "meso_gym/task.py",
                "meso_gym/uncertainty.py", "meso_gym/wrappers.py", "meso_gym/action_frames.py",
                "meso_gym/configs")
_PLANNER_SOURCES = ("meso_gym/planning", "agents/planner.py", "agents/ablations.py",
                    "agents/registry.py")


def _hash_paths(digest, paths) -> None:
    for rel in paths:
        path = _ROOT / rel
        if not path.exists():  # meso_gym/configs exists only in a built wheel
            continue
        files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for f in files:
            if "__pycache__" in f.parts:
                continue
            digest.update(str(f.relative_to(_ROOT)).encode())
            digest.update(f.read_bytes())


def agent_fingerprint(spec: str) -> str:
    """A short hash of what decides a cell's episodes: the env's and simulator's sources
    and uncertainty sets, and the agent's own code (planners, random) or committed model
    files (PPO: ``models/ppo/<set>/``, checkpoints and logs left out). A resumed run
    re-runs a cell whose fingerprint changed."""
    kind, uset, _ = parse_spec(spec)
    digest = hashlib.sha256()
    _hash_paths(digest, _ENV_SOURCES)
    if kind in PPO_KINDS:
        for f in model_files(spec):  # names and bytes, not paths: the same on every machine
            digest.update(f.name.encode())
            digest.update(f.read_bytes())
        _hash_paths(digest, ("agents/ppo_agent.py", "agents/observations.py")
                    + (("agents/hybrid.py", "meso_gym/planning/primitives.py") if kind == "hybrid" else ()))
    elif kind == "random":
        _hash_paths(digest, ("agents/random_agent.py",))
    else:
        _hash_paths(digest, _PLANNER_SOURCES)
    return digest.hexdigest()[:10]


def make_cells(agents: Sequence[str], test_sets: Sequence[str], inits: Sequence[str],
               episodes: int, seed_start: int, env_id: str = DEFAULT_ENV_ID) -> list[Cell]:
    """Every agent × test set × init, in that order (specs and names checked), on
    ``env_id``."""
    if env_id not in ENV_IDS.values():
        raise ValueError(f"unknown env {env_id!r}; valid are {', '.join(ENV_IDS.values())}")
    for spec in agents:
        parse_spec(spec)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seed_start < 0:
        raise ValueError(f"seed_start must be >= 0, got {seed_start}")
    test_sets, inits = check_test_sets(test_sets), check_inits(inits)
    prints = {a: agent_fingerprint(a) for a in agents}
    return [Cell(a, t, i, episodes, seed_start, prints[a], env_id)
            for a in agents for t in test_sets for i in inits]


_WORKER_AGENTS: dict[str, object] = {}
_WORKER_ENVS: dict[tuple, gym.Env] = {}


def threads_per_worker(processes: int) -> int:
    """Each of ``processes`` worker processes' share of numba's threads:
    ``max(1, cores // processes)``, at most numba's own limit (``NUMBA_NUM_THREADS``)."""
    import numba

    return max(1, min(numba.config.NUMBA_NUM_THREADS, (os.cpu_count() or 1) // max(processes, 1)))


def share_cores(processes: int) -> int:
    """Limit numba's threads (the simulator's batched pushes,
    :func:`~meso_gym.physics.batch_simulator.use_threads`) to this process's share of the cores when
    ``processes`` worker processes run at once (:func:`threads_per_worker`, which is
    returned). The pushes are the same with any number of threads; only contention
    changes."""
    import numba

    threads = threads_per_worker(processes)
    numba.set_num_threads(threads)
    return threads


_WORKER_THREADS = 1
"""numba threads of each worker process (:func:`_worker_init`)."""


def _worker_init() -> None:
    """Start a worker process: one thread each (the workers are the parallelism), SIGINT
    left to the main process.

    numba's thread count is set through :func:`numba.set_num_threads` only, never through
    ``NUMBA_NUM_THREADS``: numba was imported before this runs, re-reads its environment
    at every compile, and refuses a changed thread count once its threads have started
    (every worker's first compile on an empty cache then failed). The BLAS and OpenMP
    variables only reach libraries loaded after this (torch, loaded with a PPO agent).
    """
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(_WORKER_THREADS)
    import numba

    numba.set_num_threads(_WORKER_THREADS)
    # Ctrl-C reaches the whole process group: the main process handles it (stores nothing
    # partial, stops the workers)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def warm_up(agent, env: gym.Env) -> None:
    """One untimed decision and push, so that compiling or loading compiled code (numba's
    cache, torch) is not counted in the first episode's decision time; an agent whose
    codec has a ``warm_up`` (:class:`agents.hybrid.PrimitiveCodec`) also makes one push of
    each of its primitives. Agents keep no
    hidden state between decisions (the benchmark's agents return it as ``state``), and
    every episode starts with ``env.reset(seed=...)``, so this changes no row.

    Errors are not swallowed: an agent that cannot make one decision, or an env that
    cannot take it, is a broken set-up, raised as it is."""
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs, deterministic=True)
    warm_codec = getattr(getattr(agent, "codec", None), "warm_up", None)
    if warm_codec is not None:  # an agent over several primitives: each one's code once
        warm_codec(obs)
    env.step(action)


def _cell_name(spec: str, test_set: str, init: str, seeds: Sequence[int] = ()) -> str:
    where = f"cell {spec} / {test_set} / {init}"
    return where + (f", seeds {seeds[0]}-{seeds[-1]}" if len(seeds) else "")


def prepare(cell: Cell) -> tuple[object, gym.Env]:
    """The agent and env of a cell (:meth:`Cell.make_env`), cached per process, warmed up
    (:func:`warm_up`) the first time each pair is made.

    :raises HarnessError: loading the agent, making the env or warming them up failed.
    """
    spec, key = cell.agent, cell.env_key()
    agent, env = _WORKER_AGENTS.get(spec), _WORKER_ENVS.get(key)
    if agent is not None and env is not None:
        return agent, env
    try:
        if agent is None:
            agent = _WORKER_AGENTS[spec] = load_agent(spec)
        if env is None:
            env = _WORKER_ENVS[key] = cell.make_env()
        warm_up(agent, env)
    except Exception as exc:
        reraise_interrupt(exc)
        _WORKER_AGENTS.pop(spec, None)
        raise HarnessError(f"{_cell_name(spec, cell.test_set, cell.init)}: loading the agent, making the env "
                           f"or warming them up failed: {exc!r}") from exc
    return agent, env


def run_chunk(cell: Cell, seeds: Sequence[int]) -> list[dict]:
    """Rows of the episodes ``seeds`` of one cell; agents and envs are cached per process
    (:func:`prepare`). From a worker process, an exception reaches the main process with
    the worker's traceback as its ``__cause__`` (``concurrent.futures``' own)."""
    agent, env = prepare(cell)
    return [run_episode(agent, env, s, spec=cell.agent, test_set=cell.test_set, init=cell.init)
            for s in seeds]


def warm_up_agents(cells: Sequence[Cell], log: Callable[[str], None] = print,
                   threads: int | None = None) -> float:
    """Load and warm up each agent of ``cells`` once in this process (on its first cell's
    env), before any worker starts: numba compiles each function once, here, into its
    on-disk cache, which the workers then load instead of compiling the same functions
    side by side. Returns the seconds it took (the compile, on an empty cache).

    :param threads: numba threads to warm up with, the workers' own (one each), so that
        what compiles here is what they run (a batch of pushes takes the threaded kernels
        only with more than one thread); None keeps this process's.
    :raises HarnessError: an agent or env that cannot be loaded or warmed up.
    """
    import numba

    t0 = time.perf_counter()
    firsts = {}
    for cell in cells:
        firsts.setdefault(cell.agent, cell)
    before = numba.get_num_threads()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        for cell in firsts.values():
            prepare(cell)
    finally:
        numba.set_num_threads(before)
    seconds = time.perf_counter() - t0
    if seconds > 5:
        log(f"compiled and warmed up {len(firsts)} agent(s) in {seconds:.0f} s (numba's cache "
            "was empty or stale: later runs load it)")
    return seconds


def read_cell(path: Path) -> list[dict]:
    """The rows of a stored cell file, typed as :func:`run_episode` returns them."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key, value in row.items():
            if key in _INT_FIELDS:
                row[key] = int(value)
            elif key not in _STR_FIELDS:
                row[key] = float(value)
    return rows


def _csv_row(row: dict) -> dict:
    # 7 significant digits: 0.01 µm at the field of view's edge, 1e-7 of a parameter
    return {k: (format(v, ".7g") if isinstance(v, float) else v) for k, v in row.items()}


def write_rows(path: Path, rows: Sequence[dict]) -> None:
    """Write rows as CSV atomically (a temporary file renamed), so no partial file remains;
    ``.gz`` paths are gzip-compressed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(tmp, "wt", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow(_csv_row(row))
    os.replace(tmp, path)


def stored_rows(cell: Cell, cells_dir: Path) -> list[dict] | None:
    """The stored rows of ``cell``, or None when it is not stored (or its file does not
    hold exactly the cell's seeds, which then runs again)."""
    path = cells_dir / cell.filename
    if not path.exists():
        return None
    rows = read_cell(path)
    if ([r["seed"] for r in rows] != list(cell.seeds)
            or any((r["agent"], r["test_set"], r["init"]) != (cell.agent, cell.test_set, cell.init)
                   for r in rows)):
        return None
    return rows


def split_stored(cells: Sequence[Cell], cells_dir: Path) -> tuple[dict[Cell, list[dict]], list[Cell]]:
    """The rows of the cells already stored in ``cells_dir`` (:func:`stored_rows`, by
    cell), and the other cells, to run, in their order."""
    results: dict[Cell, list[dict]] = {}
    pending: list[Cell] = []
    for cell in cells:
        rows = stored_rows(cell, cells_dir)
        if rows is None:
            pending.append(cell)
        else:
            results[cell] = rows
    return results, pending


def chunk_seeds(seeds: Sequence[int], size: int) -> list[list[int]]:
    """``seeds`` in consecutive chunks of at most ``size``."""
    seeds = list(seeds)
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def run_cells(cells: Sequence[Cell], cells_dir: Path, workers: int = 1, chunk_size: int | None = None,
              progress: bool = True, log: Callable[[str], None] = print,
              desc: str = "benchmark") -> dict[Cell, list[dict]]:
    """Rows of every cell: stored cells are read back, the others run and stored.

    :param workers: worker processes (``spawn``ed, so torch-based agents are safe); 1 runs
        in this process.
    :param chunk_size: episodes per task (default: about four tasks per worker and cell,
        at most 25 episodes).
    """
    clear_stop()  # a stop asked of an earlier run in this process is not this one's
    cells_dir = Path(cells_dir)
    results, pending = split_stored(cells, cells_dir)
    if results:
        log(f"{len(results)} of {len(cells)} cells already stored in {cells_dir}, skipped")
    if not pending:
        return {cell: results[cell] for cell in cells}
    warm_up_agents(pending, log, threads=None if workers <= 1 else _WORKER_THREADS)
    total = sum(c.episodes for c in pending)
    bar = tqdm(total=total, desc=f"{desc}: {len(pending)} cells", unit="ep", disable=not progress,
               smoothing=0.05)
    chunks: dict[Cell, list[list[int]]] = {}
    for cell in pending:
        size = chunk_size or max(1, min(25, math.ceil(cell.episodes / (4 * max(workers, 1)))))
        chunks[cell] = chunk_seeds(cell.seeds, size)
    done: dict[Cell, list[dict]] = {cell: [] for cell in pending}

    def finish(cell: Cell, rows: list[dict]) -> None:
        if stop_requested():  # a Ctrl-C whose KeyboardInterrupt a finalizer swallowed
            raise KeyboardInterrupt
        done[cell].extend(rows)
        bar.update(len(rows))
        if len(done[cell]) == cell.episodes:
            try:
                write_rows(cells_dir / cell.filename, sorted(done[cell], key=lambda r: r["seed"]))
                results[cell] = read_cell(cells_dir / cell.filename)  # as a resumed run reads it
            except OSError as exc:
                raise HarnessError(f"{_cell_name(cell.agent, cell.test_set, cell.init)}: storing "
                                   f"it in {cells_dir} failed: {exc!r}") from exc

    try:
        if workers <= 1:
            for cell in pending:
                for seeds in chunks[cell]:
                    finish(cell, run_chunk(cell, seeds))
        else:
            ctx = multiprocessing.get_context("spawn")
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                        initializer=_worker_init) as pool:
                futures = {pool.submit(run_chunk, cell, seeds): (cell, seeds)
                           for cell in pending for seeds in chunks[cell]}
                try:
                    for future in cf.as_completed(futures):
                        cell, seeds = futures[future]
                        try:
                            rows = future.result()
                        except HarnessError:
                            raise
                        except BrokenProcessPool as exc:
                            raise HarnessError(f"{_cell_name(cell.agent, cell.test_set, cell.init, seeds)}"
                                               f": a worker process died: {exc}") from exc
                        except Exception as exc:  # a worker's error outside any episode
                            raise HarnessError(f"{_cell_name(cell.agent, cell.test_set, cell.init, seeds)}"
                                               f": {exc!r}") from exc
                        finish(cell, rows)
                except BaseException:  # Ctrl-C, SIGTERM or a harness error: drop the queued chunks
                    # and stop the running ones (no public API for it before Python 3.14's
                    # terminate_workers); their cells are not stored
                    processes = list((getattr(pool, "_processes", None) or {}).values())
                    pool.shutdown(wait=False, cancel_futures=True)
                    for process in processes:
                        process.terminate()
                    raise
    finally:
        bar.close()
    return {cell: results[cell] for cell in cells}


def run_cells_for_script(cells: Sequence[Cell], cells_dir: Path, what: str = "benchmark",
                         run: Callable[..., dict] | None = None, **kwargs) -> dict[Cell, list[dict]] | int:
    """:func:`run_cells` (or ``run``) as a script runs it: the rows, or the exit status with
    the message printed to stderr: 130 on Ctrl-C or SIGTERM (the stored cells kept, the same
    command goes on), 1 on a :class:`HarnessError` (its traceback, the cell; no report)."""
    run = run or run_cells

    def stored() -> str:
        done = sum(stored_rows(cell, cells_dir) is not None for cell in cells)
        return f"{done} of {len(cells)} cells are stored in {cells_dir}"

    try:
        return run(cells, cells_dir, log=lambda m: print(m, file=sys.stderr), **kwargs)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {stored()}; run the same command again to go on", file=sys.stderr)
        return 130
    except HarnessError as exc:  # the harness broke, not an agent: no result is written
        print("".join(traceback.format_exception(exc)), file=sys.stderr)
        print(f"\nerror: {exc}\nThe {what} stopped ({stored()}); no report was written. Fix the cause "
              "and run the same command again to go on.", file=sys.stderr)
        return 1
