"""Sweep training configs with Optuna: one machine by default, many machines on PostgreSQL.

One machine (a journal file under ``runs/sweeps/<study>/``; run it in several terminals
for several workers)::

    .venv/bin/python scripts/sweep.py configs/sweeps/smoke.yaml

Many machines (create the study once, then the same command on every machine)::

    .venv/bin/python scripts/sweep.py CONFIG --storage postgresql+psycopg://USER@HOST:5432/DB --create
    .venv/bin/python scripts/sweep.py CONFIG --storage postgresql+psycopg://USER@HOST:5432/DB

The report (``results/sweeps/<study>/``: trials table, best config, plots)::

    .venv/bin/python scripts/sweep.py --report STUDY [--storage URL]

Each trial trains with :func:`agents.training.train` (what ``scripts/train.py`` runs) into
``<output_dir>/<study>/trial_<n>/seed<k>/``. Ctrl-C (or SIGTERM) stops cleanly: the trial
in progress is queued again, and the same command continues the study. A worker killed
outright (SIGKILL, a crash) leaves its trial RUNNING until a worker on the same machine
starts or ends a trial: that one marks it FAIL and queues it again (on PostgreSQL the
heartbeat does the same across machines); ``--report`` lists RUNNING trials and whether
their workers are alive. See :mod:`agents.tuning.sweeps` (the workers), :mod:`agents.tuning.storage`
(the storage) and :mod:`agents.tuning.report` (the report).
"""

from __future__ import annotations

import argparse
import shlex
import sys

import optuna

from agents.signals import handle_stop_signals
from agents.tuning import config as sweep_config
from agents.tuning import report as sweep_report
from agents.tuning import storage as sweep_storage
from agents.tuning import sweeps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?", help="sweep config (configs/sweeps/*.yaml)")
    ap.add_argument(
        "--storage",
        help="SQLAlchemy URL (postgresql+psycopg://user@host:port/db) or a journal "
        "file path; default: <output_dir>/<study>/optuna.journal",
    )
    ap.add_argument("--study", help="study name (default: the config's 'study', else its file name)")
    ap.add_argument("--n-trials", type=int, help="the study's total number of trials (default: the config's)")
    ap.add_argument(
        "--create",
        action="store_true",
        help="create the study in --storage and exit (once, before the workers)",
    )
    ap.add_argument("--report", metavar="STUDY", help="write results/sweeps/STUDY/ from the study and exit")
    ap.add_argument("--out", default="results/sweeps", help="report folder root (with --report)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    # one line per trial comes from the sweep; a failed trial raises (Ctrl-C: a clean stop, no traceback)
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    command = "scripts/sweep.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )

    try:
        if args.report:
            if args.config or args.create or args.n_trials is not None:
                ap.error("--report takes only --storage and --out")
            storage = args.storage or sweep_storage.default_storage(args.report)
            out = sweep_report.write_report(args.report, storage, args.out, command=command)
            print(f"wrote {out}/")
            return 0
        if not args.config:
            ap.error("give a sweep CONFIG (or --report STUDY)")
        config = sweep_config.load_sweep_config(args.config)
        name = args.study or config.name
        storage = args.storage or sweep_storage.default_storage(name, config.output_dir)
        rdb = sweep_storage.is_rdb_url(storage)
        if args.create:
            sweeps.create_study(config, sweep_storage.open_storage(storage), name)
            print(
                f"study {name!r} is ready in {sweep_storage.safe_url(storage)}; start workers with\n"
                f"  scripts/sweep.py {args.config} --storage URL --study {name}"
            )
            return 0
        handle_stop_signals()  # Ctrl-C, kill -INT and kill -TERM stop the worker cleanly
        print(
            f"sweep {name!r}: {args.n_trials or config.n_trials} trials, "
            f"storage {sweep_storage.safe_url(storage)}, runs in {config.output_dir}/{name}/"
        )
        study = sweeps.run_worker(
            config,
            storage,
            study_name=name,
            n_trials=args.n_trials,
            create=not rdb,
            progress=not args.no_progress,
        )
        report = f"scripts/sweep.py --report {name}" + (
            f" --storage {sweep_storage.safe_url(storage)}"
            if storage != sweep_storage.default_storage(name)
            else ""
        )
        done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
        if done:
            best = max(done, key=lambda t: t.value)
            print(f"best trial {best.number}: objective {best.value:.4f}, params {best.params}")
        print(f"report: {report}")
        return 0
    except sweeps.SweepInterrupted as exc:
        again = f"; trial {exc.requeued} is queued again" if exc.requeued is not None else ""
        print(f"\nstopped{again}. Run the same command to continue.", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nstopped.", file=sys.stderr)
        return 130
    except (ValueError, sweep_storage.StorageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
