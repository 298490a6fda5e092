"""The benchmark: agents against each other on common seeds, cell by cell.

A **cell** is one agent (an :func:`agents.load_agent` spec) on one test uncertainty set
and one initial region, over episodes ``seed_start + i`` for ``i < episodes``. Every
agent of a cell plays the same seeds, so the episode's parameters, sensing, placement
and initial-pose draws (all from the env's seeded generator) are the same for all of
them, and outcomes can be paired (:func:`mcnemar_exact`).

* :func:`run_episode` plays one episode and returns its row (:data:`EPISODE_FIELDS`).
  Only the agent's own failures are the episode's outcome: an exception raised in its
  ``predict``, or an action outside the env's action space, ends the episode as an
  ``agent_error`` with the traceback in ``error``. Anything else (the env's reset or
  step on a valid action, loading or warming up the agent, a worker, the store) is a
  :class:`HarnessError` and stops the run: a harness failure is never a result.
* :func:`run_cells` warms up (compiles) each agent once, then runs the cells not yet
  stored under ``DIR/cells/`` (one CSV per cell, written when the cell is complete), in
  worker processes by chunks of episodes, with a progress bar; a rerun skips the stored
  cells, so a run stopped by an error or a signal goes on where it stopped.
* :func:`summarize`, :func:`pairwise_mcnemar`, :func:`train_test_matrix`,
  :func:`write_outputs`: the statistics, ``summary.json``, ``episodes.csv``,
  ``report.md`` and the plots.

Timing columns (``decision_ms``, ``episode_s``) are measured and vary between runs;
everything else in a row is a function of the agent, the cell and the seed.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import gzip
import hashlib
import json
import math
import multiprocessing
import os
import re
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy.stats import binomtest
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.registry import KINDS, PPO_KINDS, load_agent, model_files, parse_spec
from agents.stats import wilson
from meso_gym.envs import ENV_ID_V1, ENV_ID_V2
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, INIT_REGIONS, angle_error_pi_rad
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

EPISODE_FIELDS = (
    "agent", "test_set", "init", "seed", "success", "outcome", "pushes", "elapsed_s", "jams",
    "x0_um", "y0_um", "theta0_deg", "params",
    "final_x_um", "final_y_um", "final_theta_deg", "position_error_um", "angle_error_deg",
    "decisions", "decision_ms", "episode_s", "episode_cpu_s", "error",
)
"""Columns of an episode row. ``outcome``: ``success``, ``jammed`` (v2: a push jammed,
which ends the episode as a failure), ``fov_exit`` (the part left the field of view),
``out_of_pushes`` (truncated) or ``agent_error``; ``jams``: jammed pushes; ``params``: the
episode's true parameters (``info["params"]`` as JSON); ``x0_um`` …:
the initial true pose; ``decision_ms``: each ``predict`` call's wall time, ``;``-joined;
``episode_s``, ``episode_cpu_s``: the episode's wall and CPU time (the worker's process)."""
TIMING_FIELDS = ("decision_ms", "episode_s", "episode_cpu_s")
"""Measured columns, which differ between two runs of the same cell."""
OUTCOMES = ("success", "jammed", "fov_exit", "out_of_pushes", "agent_error")


class HarnessError(RuntimeError):
    """A failure of the benchmark itself (the env, a worker, the compile, the warm-up, the
    store), not of the agent under test: it stops the run, naming the cell, with the
    original traceback chained (``__cause__``) and, from a worker, in the message."""
_INT_FIELDS = {"seed", "success", "pushes", "jams", "decisions"}
_STR_FIELDS = {"agent", "test_set", "init", "outcome", "params", "decision_ms", "error"}


# ---- validation -------------------------------------------------------------------------
def _check_names(names: Iterable[str], valid: Iterable[str], what: str) -> list[str]:
    names, valid = list(names), list(valid)
    for name in names:
        if name not in valid:
            raise ValueError(f"unknown {what} {name!r}; valid are {', '.join(valid)}")
    if not names:
        raise ValueError(f"no {what} given; valid are {', '.join(valid)}")
    return names


PYMUNK_SUFFIX = "@pymunk"
"""A test set ``<set>@pymunk`` runs the set's episodes on the pymunk engine
(``backend="pymunk"``): the sim-to-sim gap of agents made for the quasi-static model."""
TEST_SET_NAMES = (*UNCERTAINTY_SET_NAMES, *(f"{n}{PYMUNK_SUFFIX}" for n in UNCERTAINTY_SET_NAMES))
"""Every valid test set name, in report order."""


def check_test_sets(names: Iterable[str]) -> list[str]:
    """The test set names, each one of :data:`TEST_SET_NAMES` (an uncertainty set, or one
    with :data:`PYMUNK_SUFFIX`), else a ``ValueError``."""
    return _check_names(names, TEST_SET_NAMES, "test set")


def split_test_set(test_set: str) -> tuple[str, str]:
    """``(uncertainty set, backend)`` of a test set name."""
    if test_set.endswith(PYMUNK_SUFFIX):
        return test_set.removesuffix(PYMUNK_SUFFIX), "pymunk"
    return test_set, "quasi-static"


def check_inits(names: Iterable[str]) -> list[str]:
    """The initial regions, each a key of :data:`INIT_REGIONS`, else a ``ValueError``."""
    return _check_names(names, INIT_REGIONS, "init")


# ---- one episode --------------------------------------------------------------------------
def _traceback() -> str:
    """The current exception's traceback without the lines of ``^`` markers."""
    return "\n".join(line for line in traceback.format_exc().splitlines() if line.strip(" ^~"))


def _reraise_interrupt(exc: BaseException) -> None:
    """Raise the ``KeyboardInterrupt`` behind ``exc``, if any (an interrupt that landed
    inside compiled code can surface wrapped in other exceptions): a Ctrl-C is never an
    agent's failure."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        exc, seen = exc.__context__ or exc.__cause__, seen + 1


def _in_space(space: gym.Space, action) -> bool:
    """Whether ``action`` is an element of ``space`` (a malformed action that ``contains``
    cannot even compare counts as outside)."""
    try:
        return bool(space.contains(action))
    except Exception:  # noqa: BLE001  (e.g. a dict action with the wrong keys)
        return False


ENV_IDS = {"v1": ENV_ID_V1, "v2": ENV_ID_V2}
"""The env versions a benchmark runs on, by name. v2 (the default) ends an episode as a
failure when a push jams; v1 (jams cost only their time) remakes the published v1 figures."""
DEFAULT_ENV_ID = ENV_ID_V2


def make_env(test_set: str, init: str, env_id: str = DEFAULT_ENV_ID) -> gym.Env:
    """The benchmark's env for a cell (no trajectories recorded in ``info``)."""
    uset, backend = split_test_set(test_set)
    return gym.make(env_id, uncertainty=uset, init=init, record_trajectory=False, backend=backend)


def run_episode(agent, env: gym.Env, seed: int, *, spec: str = "", test_set: str = "",
                init: str = "") -> dict:
    """Play one episode on ``env.reset(seed=seed)`` and return its row (:data:`EPISODE_FIELDS`).

    The agent is re-seeded first when it has ``reset(seed)`` (:class:`agents.random_agent.
    RandomAgent`), so its draws depend only on the seed. Each ``predict`` is timed.
    """
    t_episode, cpu_episode = time.perf_counter(), time.process_time()
    if hasattr(agent, "reset"):
        agent.reset(seed)
    try:
        obs, info = env.reset(seed=seed)
    except Exception as exc:
        _reraise_interrupt(exc)
        raise HarnessError(f"env.reset failed in {test_set}/{init}, seed {seed}: {exc!r}") from exc
    x0, y0, theta0 = (float(v) for v in info["true_pose"])
    params = dict(info["params"])
    decision_ms: list[float] = []
    state, error, first = None, "", True
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        try:
            action, state = agent.predict(obs, state=state, episode_start=np.array([first]),
                                          deterministic=True)
        except Exception as exc:  # noqa: BLE001  (the agent's failure is the episode's outcome)
            _reraise_interrupt(exc)
            error = "agent.predict: " + _traceback()
            break
        finally:
            decision_ms.append(1000.0 * (time.perf_counter() - t0))
        first = False
        if not _in_space(env.action_space, action):
            error = f"agent.predict returned an action outside the action space: {action!r}"
            break
        try:
            obs, _, terminated, truncated, info = env.step(action)
        except Exception as exc:
            _reraise_interrupt(exc)
            raise HarnessError(f"env.step failed on a valid action of {spec!r} in {test_set}/{init}, "
                               f"seed {seed}: {exc!r}") from exc
    x, y, theta = (float(v) for v in info["true_pose"])  # the last state the env reached
    success = not error and bool(info["is_success"])
    if error:
        outcome = "agent_error"
    elif success:
        outcome = "success"
    elif info.get("outcome") == "jammed":  # v2: a jam ended the episode
        outcome = "jammed"
    elif not info["in_view"]:
        outcome = "fov_exit"
    else:
        outcome = "out_of_pushes"
    row = {"agent": spec, "test_set": test_set, "init": init, "seed": int(seed),
           "success": int(success), "outcome": outcome, "pushes": int(info["pushes"]),
           "elapsed_s": float(info["elapsed_s"]), "jams": int(info["jams"]),
           "x0_um": x0, "y0_um": y0, "theta0_deg": math.degrees(theta0),
           "params": json.dumps({k: float(format(v, ".7g")) for k, v in params.items()}, sort_keys=True),
           "final_x_um": x, "final_y_um": y, "final_theta_deg": math.degrees(theta),
           "position_error_um": math.hypot(x, y),
           "angle_error_deg": math.degrees(angle_error_pi_rad(theta)),
           "decisions": len(decision_ms), "decision_ms": ";".join(f"{t:.3f}" for t in decision_ms),
           "episode_s": time.perf_counter() - t_episode,
           "episode_cpu_s": time.process_time() - cpu_episode, "error": error}
    return row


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


_ROOT = Path(__file__).resolve().parent.parent
_ENV_SOURCES = ("meso_gym/envs", "meso_gym/_kernel.py", "meso_gym/_ode_kernel.py", "meso_gym/_batch.py",
                "meso_gym/_placement.py", "meso_gym/lcp.py",
                "meso_gym/simulator.py", "meso_gym/pymunk_backend.py", "meso_gym/task.py",
                "meso_gym/model.py", "meso_gym/uncertainty.py", "meso_gym/wrappers.py",
                "meso_gym/action_frames.py", "meso_gym/configs")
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
    :func:`~meso_gym.simulator.use_threads`) to this process's share of the cores when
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
    cache, torch) is not counted in the first episode's decision time. Agents keep no
    hidden state between decisions (the benchmark's agents return it as ``state``), and
    every episode starts with ``env.reset(seed=...)``, so this changes no row.

    Errors are not swallowed: an agent that cannot make one decision, or an env that
    cannot take it, is a broken set-up, raised as it is."""
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs, deterministic=True)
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
        _reraise_interrupt(exc)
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
    cells_dir = Path(cells_dir)
    results: dict[Cell, list[dict]] = {}
    pending: list[Cell] = []
    for cell in cells:
        rows = stored_rows(cell, cells_dir)
        if rows is None:
            pending.append(cell)
        else:
            results[cell] = rows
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


# ---- statistics ----------------------------------------------------------------------------
def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of ``b`` and ``c`` discordant pairs
    (``binomtest(b, b + c, 0.5)``); 1 when there are none."""
    if b + c == 0:
        return 1.0
    return float(binomtest(b, b + c, 0.5).pvalue)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values of one family of tests, in the given order:
    with ``p_(1) ≤ … ≤ p_(m)`` sorted, ``p̃_(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j))``.
    Rejecting every test with ``p̃ ≤ α`` is Holm's step-down procedure at family-wise
    error rate ``α``."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted, running = [1.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p_values[i])))
        adjusted[i] = running
    return adjusted


def _stats(values: Sequence[float]) -> dict:
    if not len(values):
        return {"median": None, "mean": None, "p90": None, "max": None}
    a = np.asarray(values, float)
    return {"median": float(np.median(a)), "mean": float(a.mean()),
            "p90": float(np.quantile(a, 0.9)), "max": float(a.max())}


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def summarize(cell: Cell, rows: Sequence[dict]) -> dict:
    """The cell's statistics: success rate with its Wilson 95 % interval, pushes and
    elapsed time of the successes, jams, field-of-view exits, errors, final errors and
    decision times.

    ``status`` is ``"ok"``, or ``"error"`` when every episode ended in an agent error:
    such a cell measured nothing, so its ``rate`` and ``ci95`` are None, never 0 %.
    """
    n = len(rows)
    k = sum(r["success"] for r in rows)
    wins = [r for r in rows if r["success"]]
    decisions = [float(t) for r in rows for t in r["decision_ms"].split(";") if t]
    errored = n > 0 and all(r["outcome"] == "agent_error" for r in rows)
    return {
        "agent": cell.agent, "test_set": cell.test_set, "init": cell.init, "episodes": n,
        "seed_start": cell.seed_start, "status": "error" if errored else "ok", "successes": k,
        "rate": None if errored else k / n, "ci95": None if errored else list(wilson(k, n)),
        "mean_pushes": _mean([r["pushes"] for r in wins]),
        "median_pushes": _median([r["pushes"] for r in wins]),
        "mean_elapsed_s": _mean([r["elapsed_s"] for r in wins]),
        "median_elapsed_s": _median([r["elapsed_s"] for r in wins]),
        "jams": sum(r["jams"] for r in rows),
        "jammed_episodes": sum(r["jams"] > 0 for r in rows),
        "jam_free_successes": sum(r["success"] and r["jams"] == 0 for r in rows),
        "jam_failures": sum(r["outcome"] == "jammed" for r in rows),
        "fov_exits": sum(r["outcome"] == "fov_exit" for r in rows),
        "out_of_pushes": sum(r["outcome"] == "out_of_pushes" for r in rows),
        "agent_errors": sum(r["outcome"] == "agent_error" for r in rows),
        "position_error_um": _stats([r["position_error_um"] for r in rows]),
        "angle_error_deg": _stats([r["angle_error_deg"] for r in rows]),
        "decisions": len(decisions),
        "decision_ms": _stats(decisions),
        "episode_s": _stats([r["episode_s"] for r in rows]),
        "episode_cpu_s": _stats([r["episode_cpu_s"] for r in rows]),
    }


def errored_cell(rows: Sequence[dict]) -> bool:
    """Whether every episode of a cell ended in an agent error (:func:`summarize`'s
    ``status == "error"``)."""
    return bool(rows) and all(r["outcome"] == "agent_error" for r in rows)


def pairwise_mcnemar(results: dict[Cell, list[dict]]) -> list[dict]:
    """Exact McNemar tests on the paired outcomes of every pair of agents of the same test
    set and init (common seeds), each pair once, ``a`` before ``b`` in the report's
    agent order (planners first): ``a_only`` episodes ``a`` solved and ``b`` did not,
    ``b_only`` the reverse. Cells that only errored take part in no test.

    The tests of one call are one family: ``p_holm`` is each test's Holm–Bonferroni
    adjusted p-value over all of them (:func:`holm`), which is what to compare with α."""
    by_key: dict[tuple[str, str], dict[str, list[dict]]] = {}
    for cell, rows in results.items():
        if not errored_cell(rows):
            by_key.setdefault((cell.test_set, cell.init), {})[cell.agent] = rows
    tests = []
    for (test_set, init), agents in by_key.items():
        order = sorted(agents, key=_agent_order)
        for i, a in enumerate(order):
            rows_a = agents[a]
            for b in order[i + 1:]:
                rows_b = agents[b]
                pairs = dict((r["seed"], r["success"]) for r in rows_b)
                common = [(r["success"], pairs[r["seed"]]) for r in rows_a if r["seed"] in pairs]
                a_only = sum(1 for x, y in common if x and not y)
                b_only = sum(1 for x, y in common if y and not x)
                tests.append({"test_set": test_set, "init": init, "a": a, "b": b,
                              "pairs": len(common), "both": sum(1 for x, y in common if x and y),
                              "a_only": a_only, "b_only": b_only,
                              "neither": sum(1 for x, y in common if not x and not y),
                              "p_value": mcnemar_exact(a_only, b_only)})
    for t, adjusted in zip(tests, holm([t["p_value"] for t in tests]), strict=True):
        t["p_holm"] = adjusted
    return tests


def train_test_matrix(summary: Sequence[dict], kind: str) -> dict:
    """``{init: {agent: {test_set: {"rate", "ci95", "episodes"}}}}`` for the agents of
    ``kind`` (``"ppo"`` or ``"planner"``): success by the set an agent was trained or
    built for (its spec) against the set it is tested on. PPO rows are the ``ppo:<set>``
    agents (the selected seeds), or the per-seed agents where no such agent ran."""
    out: dict = {}
    plain = any(parse_spec(s["agent"])[0] == kind and parse_spec(s["agent"])[1] is not None
                and parse_spec(s["agent"])[2] is None for s in summary)
    for s in summary:
        spec_kind, uset, seed = parse_spec(s["agent"])
        if spec_kind != kind or uset is None or (plain and seed is not None):
            continue
        out.setdefault(s["init"], {}).setdefault(s["agent"], {})[s["test_set"]] = {
            "rate": s["rate"], "ci95": s["ci95"], "episodes": s["episodes"]}
    return out


def seed_spread(summary: Sequence[dict]) -> list[dict]:
    """Success of PPO across its training seeds: for each training set, test set and init
    with at least two ``ppo:<set>:seed<k>`` cells, the rate of each seed, their median
    and range (training seeds are samples too)."""
    groups: dict[tuple[str, str, str], dict[int, float]] = {}
    for s in summary:
        kind, train, seed = parse_spec(s["agent"])
        if kind in PPO_KINDS and seed is not None:
            if s["rate"] is not None:
                groups.setdefault((kind, train, s["test_set"], s["init"]), {})[seed] = s["rate"]
    out = []
    for (kind, train, test_set, init), rates in groups.items():
        if len(rates) < 2:
            continue
        out.append({"agent": f"{kind}:{train}", "train_set": train, "test_set": test_set, "init": init,
                    **spread(rates)})
    return out


def spread(rates: dict[int, float]) -> dict:
    """A rate's spread over training seeds: ``seeds`` (sorted), their ``rates``, the
    ``median``, ``min`` and ``max``."""
    values = np.array([rates[k] for k in sorted(rates)])
    return {"seeds": sorted(rates), "rates": values.tolist(), "median": float(np.median(values)),
            "min": float(values.min()), "max": float(values.max())}


def check_agents_load(agents: Sequence[str]) -> bool:
    """Load each of ``agents`` once (an explicit agent that cannot load is an error before
    any work): False, with the error printed to stderr, when one cannot."""
    for spec in agents:
        try:
            load_agent(spec)
        except FileNotFoundError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return False
    return True


def _agent_order(agent: str) -> tuple:
    kind, uset, seed = parse_spec(agent)
    return (KINDS.index(kind), UNCERTAINTY_SET_NAMES.index(uset) if uset else -1,
            -1 if seed is None else seed, agent)


# ---- outputs -------------------------------------------------------------------------------
def _fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def cell_table(summary: Sequence[dict]) -> list[str]:
    """The markdown table of every cell (what the script prints)."""
    lines = ["| agent | test set | init | episodes | successes | rate | Wilson 95 % | pushes (mean / "
             "median, successes) | elapsed s (median, successes) | jams | jam-free successes | FOV exits "
             "| out of pushes "
             "| agent errors | decision ms (median / max) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        rate, ci = ("**error**", "every episode an agent error") if s["rate"] is None else (
            f"{s['rate']:.3f}", f"[{s['ci95'][0]:.3f}, {s['ci95'][1]:.3f}]")
        lines.append(
            f"| {s['agent']} | {s['test_set']} | {s['init']} | {s['episodes']} | {s['successes']} | "
            f"{rate} | {ci} | "
            f"{_fmt(s['mean_pushes'])} / {_fmt(s['median_pushes'], '.1f')} | "
            f"{_fmt(s['median_elapsed_s'], '.1f')} | {s['jams']} | {s.get('jam_free_successes', '-')} | "
            f"{s['fov_exits']} | "
            f"{s['out_of_pushes']} | {s['agent_errors']} | "
            f"{_fmt(s['decision_ms']['median'], '.1f')} / {_fmt(s['decision_ms']['max'], '.0f')} |")
    return lines


def report_lines(meta: dict, summary: Sequence[dict], tests: Sequence[dict], matrices: dict,
                 results: dict[Cell, list[dict]], plots: Sequence[str]) -> list[str]:
    """The markdown report."""
    lines = ["# Benchmark: the planner against PPO and baselines", "",
             f"Command: `{meta['command']}`", "",
             f"Wall time {meta['wall_s']:.0f} s with {meta['workers']} worker process(es)"
             + (f" ({meta['cells_resumed']} of the cells read back from an earlier run's store, "
                f"`cells/`)" if meta.get("cells_resumed") else "")
             + f"; {len(summary)} cells, episode `i` of every agent in a cell on seed "
             f"`seed_start + i` (common seeds: the same parameter, sensing, placement and "
             f"initial-pose draws for every agent). Success: the true centre within "
             f"{GOAL_POSITION_TOL_UM:.0f} µm and the orientation within "
             f"{math.degrees(GOAL_ANGLE_TOL_RAD):.0f}° of the slot, in at most the env's push limit.",
             "", f"Env `{meta.get('env_id', DEFAULT_ENV_ID)}`: " + (
                 "a jammed push ends the episode as a failure (`jammed`)." if meta.get(
                     "env_id", DEFAULT_ENV_ID) == ENV_ID_V2 else
                 "a jam costs only its time (v1); `jam-free successes` count the successes of "
                 "episodes without one."), ""]
    n_episodes = sum(s["episodes"] for s in summary)
    cpu_s = sum(s["episode_cpu_s"]["mean"] * s["episodes"] for s in summary)
    lines += [f"CPU time of the episodes {cpu_s:.0f} s ({1000 * cpu_s / max(1, n_episodes):.0f} ms "
              f"per episode; by cell in `summary.json`, `episode_cpu_s`, and wall time `episode_s`).",
              ""]
    if meta.get("notes"):
        lines += [f"* {n}" for n in meta["notes"]] + [""]
    errored = [s for s in summary if s["rate"] is None]
    if errored:
        lines += [f"**{len(errored)} cell(s) measured nothing: every episode ended in an agent error** "
                  "(see Agent errors below): " + ", ".join(
                      f"`{s['agent']}` on {s['test_set']}/{s['init']}" for s in errored) + ".", ""]
    lines += ["## Success by cell", "",
              "Rates with Wilson 95 % intervals; pushes and elapsed time over the successes; "
              "`jams`: jammed pushes; decision time: wall time of each `predict` call, measured "
              "in the workers (contended on a shared machine).", "", *cell_table(summary), ""]
    lines += [f"![{p}]({p})" for p in plots if p == "rates.png"] + [""]
    if tests:
        lines += ["## Paired comparisons (exact McNemar)", "",
                  "On the common seeds of a cell: `a only` episodes solved by `a` and not by "
                  "`b`, `b only` the reverse; two-sided exact McNemar test "
                  f"(`binomtest(a_only, a_only + b_only, 0.5)`). The {len(tests)} tests of this "
                  "report are one family: `p (Holm)` is the Holm–Bonferroni adjusted p-value, the "
                  "one to compare with α (the raw `p` of one test among many is not).", "",
                  "| test set | init | a | b | pairs | both | a only | b only | neither | p | p (Holm) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for t in tests:
            lines.append(f"| {t['test_set']} | {t['init']} | {t['a']} | {t['b']} | {t['pairs']} | "
                         f"{t['both']} | {t['a_only']} | {t['b_only']} | {t['neither']} | "
                         f"{t['p_value']:.3g} | {t['p_holm']:.3g} |")
        lines.append("")
    for kind, title in (("ppo", "PPO by training set"),
                        ("planner", "the planner by the set it is built for")):
        m = matrices.get(kind) or {}
        if not m:
            continue
        lines += [f"## Train × test: {title}", ""]
        for init, rows in m.items():
            tests_seen = [t for t in TEST_SET_NAMES if any(t in r for r in rows.values())]
            lines += [f"`init={init}`, success rate (rows: agent, columns: test set):", "",
                      "| agent | " + " | ".join(tests_seen) + " |",
                      "|---|" + "---|" * len(tests_seen)]
            for agent in sorted(rows, key=_agent_order):
                lines.append(f"| {agent} | " + " | ".join(
                    ("-" if t not in rows[agent] else "error" if rows[agent][t]["rate"] is None
                     else f"{rows[agent][t]['rate']:.3f}")
                    for t in tests_seen) + " |")
            lines.append("")
        if "train_test.png" in plots:
            lines += ["![train_test.png](train_test.png)", ""]
    spread = seed_spread(summary)
    if spread:
        lines += ["## PPO across training seeds", "",
                  "Success of each committed training seed (`ppo:<set>:seed<k>`, "
                  "`ppo-v2:<set>:seed<k>`), with the "
                  "median and range over seeds.", "",
                  "| agent (trained on) | test set | init | seeds | rates | median | range |",
                  "|---|---|---|---|---|---|---|"]
        for g in spread:
            lines.append(f"| {g.get('agent', 'ppo:' + g['train_set'])} | {g['test_set']} | {g['init']} | "
                         f"{', '.join(map(str, g['seeds']))} | "
                         f"{', '.join(f'{r:.3f}' for r in g['rates'])} | {g['median']:.3f} | "
                         f"[{g['min']:.3f}, {g['max']:.3f}] |")
        lines.append("")
    lines += ["## Final errors", "",
              "Distance of the final true centre from the slot and orientation error (mod π), "
              "over all episodes of the cell.", "",
              "| agent | test set | init | position µm (median / p90) | angle ° (median / p90) |",
              "|---|---|---|---|---|"]
    for s in summary:
        p, a = s["position_error_um"], s["angle_error_deg"]
        lines.append(f"| {s['agent']} | {s['test_set']} | {s['init']} | {_fmt(p['median'], '.1f')} / "
                     f"{_fmt(p['p90'], '.1f')} | {_fmt(a['median'], '.2f')} / {_fmt(a['p90'], '.2f')} |")
    lines += [""] + [f"![{p}]({p})" for p in plots if p == "final_errors.png"] + [""]
    errors = [(c, r) for c, rows in results.items() for r in rows if r["outcome"] == "agent_error"]
    if errors:
        lines += ["## Agent errors", "",
                  "Episodes ended by an exception of the agent (counted as failures); the last "
                  "line of each traceback, with the seeds (full tracebacks in `episodes.csv`):", ""]
        grouped: dict[tuple[str, str], list[str]] = {}
        for c, r in errors:
            last = r["error"].strip().splitlines()[-1]
            grouped.setdefault((c.agent, last), []).append(f"{c.test_set}/{c.init}/{r['seed']}")
        for (agent, last), where in grouped.items():
            shown = ", ".join(where[:12]) + (f" and {len(where) - 12} more" if len(where) > 12 else "")
            lines.append(f"* `{agent}`: `{last}` ({len(where)}: {shown})")
        lines.append("")
    return lines


def _plot_rates(summary: Sequence[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    inits = list(dict.fromkeys(s["init"] for s in summary))
    tests = [t for t in TEST_SET_NAMES if any(s["test_set"] == t for s in summary)]
    agents = sorted(dict.fromkeys(s["agent"] for s in summary), key=_agent_order)
    fig, axes = plt.subplots(1, len(inits), figsize=(max(4.5, 1.3 * len(tests) + 0.35 * len(agents))
                                                     * len(inits), 4.2), squeeze=False, sharey=True)
    colors = plt.get_cmap("tab10")
    width = 0.8 / len(agents)
    for ax, init in zip(axes[0], inits, strict=True):
        for j, agent in enumerate(agents):
            xs, ys, lo, hi = [], [], [], []
            for i, t in enumerate(tests):
                s = next((s for s in summary if (s["agent"], s["test_set"], s["init"]) == (agent, t, init)),
                         None)
                if s is None or s["rate"] is None:  # an errored cell has no rate to draw
                    continue
                xs.append(i - 0.4 + width * (j + 0.5))
                ys.append(100 * s["rate"])
                lo.append(max(0.0, 100 * (s["rate"] - s["ci95"][0])))  # ≥ 0 up to rounding
                hi.append(max(0.0, 100 * (s["ci95"][1] - s["rate"])))
            ax.bar(xs, ys, width * 0.9, color=colors(j % 10), alpha=0.75, label=agent)
            for x, y, h in zip(xs, ys, hi, strict=True):
                label = f"{y:.0f}" if y in (0.0, 100.0) or abs(y - round(y)) < 1e-9 else f"{y:.1f}"
                ax.text(x, min(y + h + 1.5, 101), label, ha="center", va="bottom", fontsize=7)
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="none", ecolor="black", capsize=3, lw=1)
        ax.set_xticks(range(len(tests)), [f"test: {t}" for t in tests])
        ax.set_ylim(0, 108)
        ax.set_title(f"init = {init}")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success rate (%), Wilson 95 % interval")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, title="agent")
    n = {s["episodes"] for s in summary}
    fig.suptitle(f"Success rate per agent and test set ({'/'.join(map(str, sorted(n)))} episodes per cell)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_matrices(matrices: dict, path: Path) -> bool:
    import matplotlib.pyplot as plt

    panels = [(kind, init, rows) for kind in ("ppo", "planner")
              for init, rows in (matrices.get(kind) or {}).items()]
    if not panels:
        return False
    cols = len({init for _, init, _ in panels})
    kinds = list(dict.fromkeys(k for k, _, _ in panels))
    fig, axes = plt.subplots(len(kinds), cols, figsize=(4.6 * cols, 1.6 + 0.55 * max(
        len(rows) for _, _, rows in panels) * len(kinds)), squeeze=False)
    inits = list(dict.fromkeys(init for _, init, _ in panels))
    for ax in axes.flat:
        ax.set_visible(False)
    for kind, init, rows in panels:
        ax = axes[kinds.index(kind)][inits.index(init)]
        ax.set_visible(True)
        agents = sorted(rows, key=_agent_order)
        tests = [t for t in TEST_SET_NAMES if any(t in r for r in rows.values())]
        grid = np.full((len(agents), len(tests)), np.nan)
        for i, a in enumerate(agents):
            for j, t in enumerate(tests):
                if t in rows[a] and rows[a][t]["rate"] is not None:
                    grid[i, j] = 100 * rows[a][t]["rate"]
        ax.imshow(grid, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        for i in range(len(agents)):
            for j in range(len(tests)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.0f}%", ha="center", va="center",
                            color="white" if grid[i, j] < 60 else "black", fontsize=9)
        ax.set_xticks(range(len(tests)), tests)
        ax.set_yticks(range(len(agents)), agents)
        ax.set_xlabel("test set")
        ax.set_title(f"{'PPO: trained on' if kind == 'ppo' else 'planner: built for'} (rows), init = {init}",
                     fontsize=9)
    fig.suptitle("Train × test success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _plot_final_errors(results: dict[Cell, list[dict]], path: Path) -> None:
    import matplotlib.pyplot as plt

    cells = list(results)
    inits = list(dict.fromkeys(c.init for c in cells))
    tests = [t for t in TEST_SET_NAMES if any(c.test_set == t for c in cells)]
    agents = sorted(dict.fromkeys(c.agent for c in cells), key=_agent_order)
    fig, axes = plt.subplots(len(tests), len(inits), figsize=(5.2 * len(inits) + 1.5, 4.0 * len(tests)),
                             squeeze=False, sharex=True, sharey=True)
    colors = plt.get_cmap("tab10")
    for cell, rows in results.items():
        ax = axes[tests.index(cell.test_set)][inits.index(cell.init)]
        j = agents.index(cell.agent)
        pos = np.maximum([r["position_error_um"] for r in rows], 0.1)
        ang = np.maximum([r["angle_error_deg"] for r in rows], 0.01)
        ax.scatter(pos, ang, s=7, alpha=0.45, color=colors(j % 10), label=cell.agent, lw=0)
    for (i, t), (k, init) in ((a, b) for a in enumerate(tests) for b in enumerate(inits)):
        ax = axes[i][k]
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axvline(GOAL_POSITION_TOL_UM, color="grey", ls="--", lw=1)
        ax.axhline(math.degrees(GOAL_ANGLE_TOL_RAD), color="grey", ls="--", lw=1)
        ax.set_title(f"test: {t}, init = {init}", fontsize=9)
        ax.grid(alpha=0.2, which="both")
        if i == len(tests) - 1:
            ax.set_xlabel("final position error (µm)")
        if k == 0:
            ax.set_ylabel("final angle error mod π (°)")
    handles = {}
    for ax in axes.flat:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    order = [a for a in agents if a in handles]
    axes[0][-1].legend([handles[a] for a in order], order, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                       fontsize=8, markerscale=2.5, title="agent")
    fig.suptitle("Final errors (dashed: the success tolerances 76 µm and 5°; success is the "
                 "lower-left box)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, results: dict[Cell, list[dict]], meta: dict, plots: bool = True,
                  gzip_episodes: bool = False) -> dict:
    """Write ``summary.json``, ``episodes.csv`` (``episodes.csv.gz`` with ``gzip_episodes``),
    ``report.md`` and (``plots``) ``rates.png``, ``train_test.png``, ``final_errors.png``
    into ``out``; returns the summary object."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = [summarize(cell, rows) for cell, rows in results.items()]
    tests = pairwise_mcnemar(results)
    matrices = {kind: train_test_matrix(summary, kind) for kind in ("ppo", "planner")}
    written = []
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        _plot_rates(summary, out / "rates.png")
        written.append("rates.png")
        if _plot_matrices(matrices, out / "train_test.png"):
            written.append("train_test.png")
        _plot_final_errors(results, out / "final_errors.png")
        written.append("final_errors.png")
    doc = {**meta, "cells": summary, "mcnemar": tests, "train_test": matrices,
           "ppo_seed_spread": seed_spread(summary), "plots": written}
    (out / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    episodes = out / ("episodes.csv.gz" if gzip_episodes else "episodes.csv")
    write_rows(episodes, [row for rows in results.values() for row in rows])
    (out / ("episodes.csv" if gzip_episodes else "episodes.csv.gz")).unlink(missing_ok=True)
    (out / "report.md").write_text("\n".join(report_lines(meta, summary, tests, matrices, results,
                                                          written)) + "\n")
    return doc
