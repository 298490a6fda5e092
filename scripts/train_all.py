"""Train the committed PPO runs: every (set, seed), a few runs at a time, resumable.

    python scripts/train_all.py --jobs 2                       # what models/ppo/ holds
    python scripts/train_all.py --runs paper:0-4,2x:0-2 --jobs 2
    python scripts/train_all.py --env v2 --runs 2x:0-2,4x:0-2 --jobs 1   # what models/ppo_v2/ holds

Each run is ``scripts/train.py configs/ppo/<set>.yaml --seed k --out models/ppo/<set>/seed<k>``
in its own process (one torch thread each, and the machine's cores shared out among the
runs' numba threads, so ``--jobs`` runs use the cores without oversubscribing them: two
runs of two numba threads each on two cores train 4 to 12 times slower, the threaded
push step waiting on its descheduled threads). A run
with a ``summary.json`` is skipped, one with a folder is continued with ``--resume`` (from
its checkpoint, or afresh when it stopped before one), so an interrupted campaign restarts
where it stopped. Each run's output goes to its ``models/ppo/<set>/seed<k>.log``. With
``--env v2`` the runs are ``configs/ppo/<set>-v2.yaml`` into ``models/ppo_v2/<set>/seed<k>``
(PegInHole-v2, where a jam fails the episode: the v1 run of the same seed fine-tuned); with
``--env hybrid`` ``configs/ppo/hybrid-<set>.yaml`` into ``models/hybrid/<set>/seed<k>`` (PPO
over the planner's primitives, docs/hybrid.md). Ctrl-C,
``kill -INT`` and ``kill -TERM`` stop the runs (each leaves its folder resumable).

On a Dask cluster (``dask scheduler`` and ``dask worker ADDRESS --nthreads 1`` processes on
several machines; docs/distributed.md)::

    python scripts/train_all.py --scheduler tcp://HOST:8786

each run is one task (the first runs first), trained by a worker in a child process
(``scripts/train.py``, one numba, torch and BLAS thread), with the same skipping and
resuming. The shared-filesystem model: the workers see this working directory, the configs
and the models folder at the same absolute paths as the client (an NFS home, a cluster's
shared scratch); each task runs in this directory and writes its run folder and log where
the client says, ``MODELS/<set>/seed<k>`` and ``seed<k>.log`` (``--models`` to choose
MODELS). A worker whose versions or sources differ from the client's is refused; one killed
mid-run stops its run (resumable), which Dask runs again on another worker.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from agents.signals import handle_stop_signals

DEFAULT_RUNS = "paper:0-1,nominal:0,2x:0,4x:0,paper:2-4,nominal:1-2,2x:1-2,4x:1-2"
"""The committed campaign, most needed first: 5 seeds of ``paper``, 3 of each other set."""
CAMPAIGNS = {
    "v1": ("{set}", Path("models/ppo")),
    "v2": ("{set}-v2", Path("models/ppo_v2")),
    "hybrid": ("hybrid-{set}", Path("models/hybrid")),
}
"""Campaign → (config name under ``configs/ppo/``, ``{set}`` its placeholder; models folder)."""
PATTERN, MODELS = CAMPAIGNS["v1"]


def config_path(train_set: str) -> str:
    """The config of ``train_set``'s runs in the chosen campaign."""
    return f"configs/ppo/{PATTERN.format(set=train_set)}.yaml"


def parse_runs(text: str) -> list[tuple[str, int]]:
    """``"paper:0-4,2x:1"`` → ``[("paper", 0), ..., ("2x", 1)]``."""
    runs = []
    for item in filter(None, text.split(",")):
        m = re.fullmatch(r"([\w-]+):(\d+)(?:-(\d+))?", item.strip())
        if not m:
            raise ValueError(f"bad run {item!r}; expected <set>:<seed> or <set>:<first>-<last>")
        first, last = int(m.group(2)), int(m.group(3) or m.group(2))
        if not Path(config_path(m.group(1))).is_file():
            raise ValueError(f"no config {config_path(m.group(1))} for run {item!r}")
        runs += [(m.group(1), s) for s in range(first, last + 1)]
    return runs


def command(train_set: str, seed: int) -> list[str] | None:
    out = MODELS / train_set / f"seed{seed}"
    if (out / "summary.json").is_file():
        return None
    cmd = [
        sys.executable,
        "scripts/train.py",
        config_path(train_set),
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--no-progress",
    ]
    if out.is_dir() and any(out.iterdir()):
        cmd.append("--resume")  # from its checkpoint, or afresh if it stopped before one
    return cmd


def child_env(jobs: int, cores: int | None = None) -> dict[str, str]:
    """The environment of each run: ``NUMBA_NUM_THREADS`` set to its share of the cores
    (at least 1), unless the caller set it."""
    env = dict(os.environ)
    if "NUMBA_NUM_THREADS" not in env:
        env["NUMBA_NUM_THREADS"] = str(max(1, (cores or os.cpu_count() or 1) // max(1, jobs)))
    return env


def cluster_runs(runs: list[tuple[str, int]], root: Path | None = None) -> list:
    """The runs as tasks (:class:`agents.training.distributed.TrainingRun`): the config relative to
    ``root`` (the working directory, where each task runs), the run folder and log at
    absolute paths (the shared-filesystem model)."""
    from agents.training.distributed import TrainingRun

    root = (root or Path.cwd()).resolve()
    models = root / MODELS  # MODELS itself when absolute
    return [
        TrainingRun(name=f"{s}:{k}", config=config_path(s), seed=k,
                    out=str(models / s / f"seed{k}"), log=str(models / s / f"seed{k}.log"), root=str(root))
        for s, k in runs
    ]


def train_on_cluster(scheduler: str, runs: list[tuple[str, int]]) -> int:
    """Train ``runs`` on the Dask cluster (:func:`agents.training.distributed.run_training_distributed`);
    the exit status: 0, 1 (a run failed, or the cluster: a worker, a check), 2 (a bad
    address or config), 130 (interrupted: the runs under way stopped resumable)."""
    import traceback

    import yaml

    from agents.distributed import parse_scheduler
    from agents.training.distributed import run_training_distributed

    try:
        parse_scheduler(scheduler)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not runs:
        return 0
    for train_set in dict.fromkeys(s for s, _ in runs):
        config = yaml.safe_load(Path(config_path(train_set)).read_text()) or {}
        if config.get("torch_threads", 1) != 1:
            print(f"error: {config_path(train_set)} sets torch_threads "
                  f"{config['torch_threads']}; a cluster's runs train with one thread each", file=sys.stderr)
            return 2
    from agents.evaluation.episodes import HarnessError

    tasks = cluster_runs(runs)
    for task in tasks:
        Path(task.out).parent.mkdir(parents=True, exist_ok=True)
    try:
        results = run_training_distributed(tasks, scheduler, log=lambda m: print(m, file=sys.stderr))
    except KeyboardInterrupt:
        print("\ninterrupted; rerun the same command to continue (runs resume from their checkpoints)")
        return 130
    except HarnessError as exc:
        print("".join(traceback.format_exception(exc)), file=sys.stderr)
        print(f"\nerror: {exc}\nThe campaign stopped; the finished runs are kept, rerun the same "
              "command to go on.", file=sys.stderr)
        return 1
    failed = [f"{name} (exit {r['returncode']} on {r['host']})" for name, r in results.items()
              if r["returncode"] not in (0, None)]
    if failed:
        print("failed: " + ", ".join(failed) + f" (see {MODELS}/<set>/seed<k>.log)", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--runs",
        default=DEFAULT_RUNS,
        help="runs to train, <set>:<seed> or <set>:<first>-<last>, comma-separated "
        "(default: the committed campaign)",
    )
    parser.add_argument(
        "--jobs", type=int, default=2, help="runs trained at once, one process and one core each"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="train on the Dask cluster of this scheduler (tcp://HOST:8786), or local:N worker "
        "processes, one run per task; --jobs is then the cluster's (docs/distributed.md)",
    )
    parser.add_argument(
        "--models",
        metavar="DIR",
        help="the models folder the runs are written to (default models/ppo; --env v2: models/ppo_v2)",
    )
    parser.add_argument(
        "--env",
        choices=sorted(CAMPAIGNS),
        default="v1",
        help="v1: configs/ppo/<set>.yaml into models/ppo/; v2: configs/ppo/<set>-v2.yaml "
        "into models/ppo_v2/; hybrid: configs/ppo/hybrid-<set>.yaml into models/hybrid/ "
        "(default v1)",
    )
    args = parser.parse_args(argv)
    global PATTERN, MODELS
    PATTERN, MODELS = CAMPAIGNS[args.env]
    if args.models:
        MODELS = Path(args.models)
    handle_stop_signals()  # as scripts/train.py: Ctrl-C, kill -INT and kill -TERM stop the campaign
    try:
        runs = parse_runs(args.runs)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    todo = [(s, k, c) for s, k in runs if (c := command(s, k)) is not None]
    print(f"{len(runs) - len(todo)} of {len(runs)} runs already finished; {len(todo)} to train")
    if args.scheduler:
        return train_on_cluster(args.scheduler, [(s, k) for s, k, _ in todo])
    running: list[tuple[str, int, subprocess.Popen]] = []
    failed = []
    bar = tqdm(total=len(todo), unit="run")
    try:
        while todo or running:
            while todo and len(running) < args.jobs:
                train_set, seed, cmd = todo.pop(0)
                (MODELS / train_set).mkdir(parents=True, exist_ok=True)
                log = open(MODELS / train_set / f"seed{seed}.log", "a")  # noqa: SIM115
                running.append((train_set, seed, subprocess.Popen(
                    cmd, stdout=log, stderr=subprocess.STDOUT, env=child_env(args.jobs))))
            time.sleep(5)
            for item in list(running):
                train_set, seed, proc = item
                if proc.poll() is not None:
                    running.remove(item)
                    bar.update(1)
                    if proc.returncode != 0:
                        failed.append(f"{train_set}:{seed} (exit {proc.returncode})")
                    bar.set_postfix(last=f"{train_set}:{seed}", failed=len(failed))
    except KeyboardInterrupt:
        for *_, proc in running:
            proc.terminate()  # SIGTERM: each run stops as on Ctrl-C
        for *_, proc in running:
            try:
                proc.wait(timeout=120)  # its last checkpoint or model being written
            except subprocess.TimeoutExpired:
                proc.kill()
        print("\ninterrupted; rerun the same command to continue (runs resume from their checkpoints)")
        return 130
    finally:
        bar.close()
    if failed:
        print("failed: " + ", ".join(failed) + f" (see {MODELS}/<set>/seed<k>.log)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
