"""The benchmark and the training campaign on Dask (agents/distributed.py,
agents/evaluation/distributed.py, agents/training/distributed.py; ``--scheduler``).

A real cluster on 127.0.0.1: ``dask scheduler`` and two ``dask worker --nthreads 1``
processes (no nanny, so that a SIGKILL kills the worker itself), started once for the module
and stopped at its end, also when a test fails. The cluster run is compared with the local
run (``--workers 1``) row by row; workers whose versions differ or that cannot import the
project are refused; a stored shard is not run again; a harness failure in a worker stops
the run; a training run is one task; and, last (it leaves one worker), a worker killed by
SIGKILL mid-run loses no row.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from script_module import load_script

pytest.importorskip("distributed", reason="dask's distributed is not installed: pip install '.[distributed]'")

from agents import distributed as dd  # noqa: E402
from agents.evaluation import distributed as db  # noqa: E402
from agents.evaluation.episodes import TIMING_FIELDS, HarnessError  # noqa: E402
from agents.evaluation.runner import Cell, make_cells, read_cell, run_chunk, write_rows  # noqa: E402
from agents.training import distributed as dt  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "benchmark.py"
DASK = Path(sys.executable).with_name("dask")
RUN = ["--agents", "planner:paper,random", "--test-sets", "4x", "--init", "wide", "--episodes", "24",
       "--seed-start", "1000", "--no-plots"]
"""The small benchmark of these tests: 2 cells of 24 episodes (the planner's about 0.2 s each,
about half of them successes)."""
CHUNK = ["--chunk-size", "3"]

_BREAK_WORKER = '''
import os
if os.environ.get("BREAK_WORKER") == "versions":   # another numba than the client's
    import importlib.metadata as _md
    _version = _md.version
    _md.version = lambda name: "0.0.0" if name == "numba" else _version(name)
elif os.environ.get("BREAK_WORKER") == "import":   # the project not installed
    import sys
    class _NoProject:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("agents", "meso_gym"):
                raise ModuleNotFoundError(f"No module named {name!r}")
    sys.meta_path.insert(0, _NoProject())
'''


class Cluster:
    """``dask scheduler`` and ``dask worker`` subprocesses in ``tmp`` (random free ports,
    no dashboards), with a client of the scheduler to look at them."""

    def __init__(self, tmp: Path):
        self.tmp, self.procs, self.workers = tmp, [], {}
        self.client = None

    def _spawn(self, args: list[str], name: str, env: dict | None = None) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115  (the process's, closed with it)
        proc = subprocess.Popen([str(DASK), *args], cwd=self.tmp, stdout=log, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)
        self.procs.append(proc)
        return proc

    def start(self, workers: int = 2) -> Cluster:
        file = self.tmp / "scheduler.json"
        self._spawn(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(file)], "scheduler")
        deadline = time.monotonic() + 60
        while not (file.exists() and file.read_text().strip().endswith("}")):
            assert time.monotonic() < deadline, (self.tmp / "scheduler.log").read_text()
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        for i in range(workers):
            self.start_worker(f"w{i}")
        from distributed import Client

        self.client = Client(self.address, timeout="30s")
        self.wait_for(workers)
        return self

    def start_worker(self, name: str, env: dict | None = None) -> subprocess.Popen:
        self.workers[name] = self._spawn(
            ["worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
             "--name", name, "--local-directory", str(self.tmp / "scratch")], name, env)
        return self.workers[name]

    def wait_for(self, n: int, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while len(self.client.nthreads()) != n:
            logs = {p.name: p.read_text()[-2000:] for p in self.tmp.glob("*.log")}
            assert time.monotonic() < deadline, logs
            time.sleep(0.1)

    def address_of(self, name: str) -> str:
        workers = self.client.scheduler_info(n_workers=-1)["workers"]
        return next(addr for addr, w in workers.items() if w["name"] == name)

    def stop_worker(self, name: str) -> None:
        proc = self.workers.pop(name)
        proc.terminate()
        proc.wait(timeout=30)

    def stop(self) -> None:
        """Stop the workers, then the scheduler (SIGTERM, then SIGKILL after 10 s)."""
        if self.client is not None:
            self.client.close()
        for group in (self.procs[1:], self.procs[:1]):
            for proc in group:
                if proc.poll() is None:
                    proc.terminate()
            for proc in group:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c.start()
    finally:
        c.stop()


@pytest.fixture(scope="module")
def script():
    return load_script("benchmark")


@pytest.fixture(scope="module")
def local_run(script, tmp_path_factory):
    """The small benchmark run locally (``--workers 1``): its output folder."""
    out = tmp_path_factory.mktemp("local") / "bench"
    assert script.main([*RUN, "--workers", "1", "--out", str(out)]) == 0
    return out


@contextmanager
def _benchmark_client(*args: str) -> Iterator[subprocess.Popen]:
    """``scripts/benchmark.py ARGS`` running in the repository (its stdout and stderr piped),
    killed on the way out if it still runs."""
    client = subprocess.Popen([sys.executable, str(SCRIPT), *args],
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield client
    finally:
        if client.poll() is None:
            client.kill()
            client.communicate()


def _episodes(out: Path) -> list[dict]:
    """The rows of ``episodes.csv`` as written (strings), timing columns left out."""
    with open(out / "episodes.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in csv.DictReader(f)]


def _successes(out: Path) -> list[tuple]:
    doc = json.loads((out / "summary.json").read_text())
    return [(c["agent"], c["test_set"], c["init"], c["episodes"], c["successes"]) for c in doc["cells"]]


def _same_as_local(out: Path, local: Path) -> None:
    assert _episodes(out) == _episodes(local)  # every outcome field, bit for bit as stored
    assert _successes(out) == _successes(local)
    for cell in (local / "cells").glob("*.csv"):
        assert (out / "cells" / cell.name).is_file()
    assert not list((out / "cells" / "shards").glob("*/*"))  # assembled: no shard left


# ---- without a cluster --------------------------------------------------------------------------
def test_fingerprint_differences_are_named():
    mine = dd.environment_fingerprint()
    assert set(mine["packages"]) == set(dd.FINGERPRINT_PACKAGES)
    assert mine["packages"]["numba"] != "not installed"
    assert dd.fingerprint_differences(mine, mine) == []
    other = json.loads(json.dumps(mine))
    other["packages"]["torch"], other["sources"] = "1.0", "0" * 16
    diff = dd.fingerprint_differences(mine, other)
    assert diff[0] == f"torch 1.0 (the client has {mine['packages']['torch']})"
    assert "sources differ" in diff[1]
    assert dd.refusal(mine, dd.probe(), 1) is None
    assert "--nthreads 1" in dd.refusal(mine, dd.probe(), 4)
    assert "cannot import the project" in dd.refusal(mine, ModuleNotFoundError("No module named 'agents'"), 1)


def test_scheduler_addresses_and_the_training_env():
    assert dd.parse_scheduler("local:3") == 3 and dd.parse_scheduler("tcp://10.0.0.5:8786") is None
    assert dd.parse_scheduler("node7:8786") is None
    for bad in ("local:0", "tcp://host", "nowhere"):
        with pytest.raises(ValueError):
            dd.parse_scheduler(bad)
    env = dt.training_env({"PATH": "/bin", "NUMBA_NUM_THREADS": "8"})
    assert {k: env[k] for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")} == {
        "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def test_shards_aim_at_seconds_of_work_and_keep_every_worker_busy(tmp_path):
    cells = make_cells(["random", "planner:paper"], ["paper"], ["paper"], 100, 0)
    shards = db._Shards(cells, tmp_path, None)
    assert shards.next(4) == (cells[0], list(range(10)))  # FIRST_SHARD before any time is known
    shards._learn(cells[0], [{"episode_s": 0.5}] * 10)  # 0.5 s an episode: 40 episodes in 20 s
    assert len(shards.next(1)[1]) == 40
    assert len(shards.next(8)[1]) == 10  # 150 episodes left over 8 workers: at most 10 a shard
    shards._learn(cells[0], [{"episode_s": 0.001}] * 10)
    assert len(shards.next(1)[1]) == 40  # the random cell's last 40; then the planner's, unknown
    assert shards.next(1) == (cells[1], list(range(10)))
    assert len(db._Shards(cells, tmp_path, 7).next(4)[1]) == 7  # --chunk-size


class _FakeClient:
    def __init__(self, reports):
        self.reports = reports

    def nthreads(self):
        return {a: 1 for a in self.reports}

    def run(self, fn, workers, on_error):
        return {a: self.reports[a] for a in workers}


def test_a_cluster_of_refused_workers_is_a_harness_error():
    pool = dd.WorkerPool(_FakeClient({"tcp://a:1": ModuleNotFoundError("No module named 'agents'")}),
                         log=lambda m: None)
    with pytest.raises(HarnessError, match="every worker was refused.*cannot import the project"):
        pool.wait(5)


# ---- on the cluster -------------------------------------------------------------------------------
def test_a_cluster_run_gives_the_rows_of_a_local_run(cluster, script, local_run, tmp_path, capsys):
    out = tmp_path / "bench"
    assert script.main([*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)]) == 0
    _same_as_local(out, local_run)
    doc = json.loads((out / "summary.json").read_text())
    meta = doc["distributed"]
    assert meta["scheduler"] == cluster.address and meta["shards_run"] == 16 and meta["refused"] == {}
    assert sum(w["episodes"] for w in meta["workers"].values()) == 48
    assert set(meta["workers"]) <= set(cluster.client.nthreads())
    assert all(w["warm_up_s"] >= 0 for w in meta["workers"].values())
    assert doc["env_fingerprint"] == dd.environment_fingerprint()
    assert json.loads((local_run / "summary.json").read_text())["env_fingerprint"] == doc["env_fingerprint"]
    report = (out / "report.md").read_text()
    assert f"Run on the Dask cluster `{cluster.address}`" in report and "Warm-up" in report
    # a rerun reads the stored cells and sends nothing
    assert script.main([*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)]) == 0
    assert "2 of 2 cells already stored" in capsys.readouterr().err
    _same_as_local(out, local_run)


def test_a_resumed_client_skips_its_stored_shards(cluster, script, local_run, tmp_path, capsys):
    out = tmp_path / "bench"
    cells = make_cells(["planner:paper", "random"], ["4x"], ["wide"], 24, 1000)
    stored = cells[1], [1003, 1004, 1005]  # one shard of the random cell, as an earlier client stored it
    rows = run_chunk(*stored)
    for row in rows:
        row["episode_s"] = 123.0  # a mark: these rows are read back, not run again
    write_rows(db.shard_path(stored[0], out / "cells", stored[1]), rows)
    assert script.main([*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)]) == 0
    assert "1 shard(s) of 1 cell(s) already stored" in capsys.readouterr().err
    doc = json.loads((out / "summary.json").read_text())
    assert (doc["distributed"]["shards_resumed"], doc["distributed"]["shards_run"]) == (1, 15)
    random_rows = read_cell(out / "cells" / cells[1].filename)
    assert [r["seed"] for r in random_rows if r["episode_s"] == 123.0] == [1003, 1004, 1005]
    _same_as_local(out, local_run)


def test_a_client_stopped_by_sigterm_keeps_its_shards_and_goes_on(cluster, script, local_run, tmp_path,
                                                                  capsys):
    out = tmp_path / "bench"
    with _benchmark_client(*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)) as client:
        deadline = time.monotonic() + 120
        while not list((out / "cells" / "shards").glob("*/*.csv")):
            assert client.poll() is None and time.monotonic() < deadline, client.communicate()[1][-3000:]
            time.sleep(0.02)
        client.send_signal(signal.SIGTERM)
        _, err = client.communicate(timeout=60)
    assert client.returncode == 130, err[-3000:]
    assert "shard(s) of unfinished cells are stored" in err and "run the same command again" in err
    kept = len(list((out / "cells" / "shards").glob("*/*.csv")))
    deadline = time.monotonic() + 30
    while any(cluster.client.processing().values()):  # its tasks cancelled, not left running
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert script.main([*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)]) == 0
    assert kept and f"{kept} shard(s) of " in capsys.readouterr().err  # read back, not run again
    _same_as_local(out, local_run)


def test_a_harness_failure_on_a_worker_stops_the_run(cluster, tmp_path):
    (cell,) = make_cells(["random"], ["4x"], ["wide"], 4, 0)
    wrong = Cell(**{**cell.__dict__, "fingerprint": "0123456789"})  # other model files on the workers
    with pytest.raises(HarnessError, match="agent 'random' differs from the client's") as info:
        db.run_cells_distributed([wrong], tmp_path / "cells", cluster.address, chunk_size=2, progress=False,
                                 log=lambda m: None)
    assert "run_shard" in "".join(__import__("traceback").format_exception(info.value))  # the worker's frames
    assert not (tmp_path / "cells" / wrong.filename).exists()


def test_mismatching_workers_are_refused(cluster, script, local_run, tmp_path, capsys):
    inject = tmp_path / "inject"
    inject.mkdir()
    (inject / "sitecustomize.py").write_text(_BREAK_WORKER)
    for name in ("versions", "import"):
        env = {**os.environ, "PYTHONPATH": str(inject), "BREAK_WORKER": name}
        cluster.start_worker(f"bad-{name}", env=env)
    try:
        cluster.wait_for(4)
        bad = {name: cluster.address_of(f"bad-{name}") for name in ("versions", "import")}
        out = tmp_path / "bench"
        assert script.main([*RUN, *CHUNK, "--scheduler", cluster.address, "--out", str(out)]) == 0
        err = capsys.readouterr().err
        version = dd.environment_fingerprint()["packages"]["numba"]
        assert (f"error: worker {bad['versions']} refused: its environment differs from the client's: "
                f"numba 0.0.0 (the client has {version})") in err
        assert f"error: worker {bad['import']} refused: cannot import the project" in err
        doc = json.loads((out / "summary.json").read_text())
        assert set(doc["distributed"]["refused"]) == set(bad.values())
        assert not set(doc["distributed"]["workers"]) & set(bad.values())  # no shard of theirs
        assert "2 worker(s) refused" in (out / "report.md").read_text()
        _same_as_local(out, local_run)
    finally:
        for name in ("versions", "import"):
            cluster.stop_worker(f"bad-{name}")
    cluster.wait_for(2)


def test_train_all_on_the_cluster_trains_each_run_once(cluster, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(REPO)  # the campaign's configs/ppo/, as in the local mode
    train_all = load_script("train_all")
    models = tmp_path / "models"
    argv = ["--runs", "smoke:0", "--scheduler", cluster.address, "--models", str(models)]
    assert train_all.main(argv) == 0
    run = models / "smoke" / "seed0"
    assert json.loads((run / "summary.json").read_text())["seed"] == 0
    assert (models / "smoke" / "seed0.log").is_file()
    assert train_all.main(argv) == 0  # finished: skipped, nothing sent
    assert "1 of 1 runs already finished; 0 to train" in capsys.readouterr().out


def test_a_worker_killed_mid_run_loses_no_row(cluster, local_run, tmp_path):
    """SIGKILL to a worker while it runs a shard, once shards have come back: the scheduler
    runs its shards on the other worker and the run ends with the local run's rows and
    successes, each seed once (this test runs last: it leaves the cluster one worker)."""
    out = tmp_path / "bench"
    victim = cluster.address_of("w1")
    with _benchmark_client(*RUN, "--chunk-size", "6", "--scheduler", cluster.address,
                           "--out", str(out)) as client:
        deadline = time.monotonic() + 120
        while True:
            assert client.poll() is None and time.monotonic() < deadline, client.communicate()[1][-3000:]
            running = cluster.client.processing([victim])[victim]
            if list((out / "cells" / "shards").glob("*/*.csv")) and any(
                    str(k).startswith("run_shard") for k in running):
                break
            time.sleep(0.02)
        cluster.workers["w1"].send_signal(signal.SIGKILL)  # mid-shard
        cluster.workers["w1"].wait(timeout=30)
        _, err = client.communicate(timeout=180)
    assert client.returncode == 0, err[-3000:]
    assert f"worker {victim} left the cluster" in err
    assert json.loads((out / "summary.json").read_text())["distributed"]["lost"] == [victim]
    _same_as_local(out, local_run)
    for cell in make_cells(["planner:paper", "random"], ["4x"], ["wide"], 24, 1000):
        assert [r["seed"] for r in read_cell(out / "cells" / cell.filename)] == list(cell.seeds)
