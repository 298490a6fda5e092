"""Where a sweep's study is stored: a journal file on one machine, or a database (PostgreSQL)
that workers on several machines share; :func:`open_storage` opens either.

**Workers started all at once** on a fresh database: Optuna creates its tables (and a
study) on first use, and two processes creating them at the same moment collide in
PostgreSQL's catalog (``duplicate key value violates unique constraint
"pg_type_typname_nsp_index"``). On PostgreSQL, opening a storage and creating a study hold
an advisory lock of the database (:data:`SCHEMA_LOCK_KEY`), so they happen one process at
a time; on other databases a collision (an ``IntegrityError``, a table that "already
exists") is retried after a short random backoff.

Split from :mod:`agents.tuning.sweeps` (the study, its workers and trials) so that each module is
one concern: the workers, the report (:mod:`agents.tuning.report`) and ``scripts/sweep.py``
open their storage here.
"""

from __future__ import annotations

import contextlib
import random
import time
import warnings
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import optuna

from agents.tuning.config import DEFAULT_OUTPUT_DIR

__all__ = [
    "JOURNAL_NAME",
    "SCHEMA_LOCK_KEY",
    "SCHEMA_RETRIES",
    "StorageError",
    "default_storage",
    "is_rdb_url",
    "normalize_url",
    "open_storage",
    "safe_url",
    "schema_lock",
]

JOURNAL_NAME = "optuna.journal"
"""The default storage: ``<output_dir>/<study>/optuna.journal`` (Optuna's JournalStorage)."""


class StorageError(RuntimeError):
    """A storage URL that cannot be opened (unreachable server, bad URL, missing driver)."""


def default_storage(study: str, output_dir: str = DEFAULT_OUTPUT_DIR) -> str:
    """The one-machine default: a journal file under the study's output folder."""
    return str(Path(output_dir) / study / JOURNAL_NAME)


def is_rdb_url(url: str) -> bool:
    """Whether ``url`` names an SQLAlchemy database (``dialect[+driver]://...``), not a file."""
    return "://" in url


def safe_url(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1] if "@" in url else url


def normalize_url(url: str) -> str:
    """``postgresql://`` gets the psycopg (3) driver, the one this project installs."""
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


SCHEMA_LOCK_KEY = zlib.crc32(b"meso_gym: optuna schema and studies")
"""The PostgreSQL advisory lock (``pg_advisory_lock``, a key of the database) held while a
process creates Optuna's tables or a study: processes started together take turns."""
SCHEMA_RETRIES = 6
"""Attempts at opening an RDB storage (or creating a study) that collides with another
process creating the same tables or rows (databases without the advisory lock)."""


def _is_creation_race(exc: BaseException) -> bool:
    """Whether ``exc`` is two processes creating the same tables or rows at once: an
    ``IntegrityError`` (a unique constraint of the catalog or of Optuna's tables) or a
    table that "already exists"."""
    from sqlalchemy import exc as sa_exc

    if isinstance(exc, sa_exc.IntegrityError):
        return True
    return isinstance(exc, sa_exc.ProgrammingError | sa_exc.OperationalError) and "already exists" in str(exc)


@contextlib.contextmanager
def schema_lock(url: str):
    """Hold :data:`SCHEMA_LOCK_KEY` on the PostgreSQL database ``url`` (on a connection of
    its own, released when the block ends, or by the server when the process dies); on other
    URLs, nothing."""
    if not url.startswith("postgresql"):
        yield
        return
    import sqlalchemy

    engine = sqlalchemy.create_engine(
        url, poolclass=sqlalchemy.pool.NullPool, connect_args={"connect_timeout": 10}
    )
    try:
        with engine.connect() as conn:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:key)"), {"key": SCHEMA_LOCK_KEY})
            conn.commit()
            try:
                yield
            finally:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:key)"), {"key": SCHEMA_LOCK_KEY})
                conn.commit()
    finally:
        engine.dispose()


def _creating(url: str, make: Callable[[], Any]) -> Any:
    """``make()`` under :func:`schema_lock`, retried after a short random backoff (0.1 to
    about 3 s, doubling) while it collides with another process creating the same tables or
    rows (:func:`_is_creation_race`), at most :data:`SCHEMA_RETRIES` times."""
    for attempt in range(SCHEMA_RETRIES):
        try:
            with schema_lock(url):
                return make()
        except Exception as exc:
            if attempt == SCHEMA_RETRIES - 1 or not _is_creation_race(exc):
                raise
        time.sleep(0.1 * 2**attempt * (1 + random.random()))
    raise AssertionError("unreachable")


def open_storage(url: str, heartbeat: Mapping | None = None) -> optuna.storages.BaseStorage:
    """An Optuna storage for ``url``.

    :param url: an SQLAlchemy URL (``postgresql+psycopg://user@host:port/db``: an
        ``RDBStorage``), or a file path: Optuna's ``JournalStorage`` on a journal file, safe
        for several processes on one machine.
    :param heartbeat: ``interval_s``, ``grace_s``, ``max_retry`` for an RDB storage's
        heartbeat and retry of stale trials (workers pass it; reports do not).
    :raises StorageError: when the storage cannot be opened, with the reason.
    """
    if not is_rdb_url(url):
        path = Path(url)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
        except OSError as exc:
            raise StorageError(f"cannot open the journal file {url!r}: {exc}") from None
    url = normalize_url(url)
    if url.startswith("sqlite"):
        warnings.warn(
            "SQLite is not safe under concurrent writers ('database is locked'); use the default "
            "journal file on one machine and PostgreSQL across machines",
            stacklevel=2,
        )
    engine_kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if url.startswith("postgresql"):
        engine_kwargs["connect_args"] = {"connect_timeout": 10}
    kwargs: dict[str, Any] = {}
    if heartbeat is not None:
        kwargs = {
            "heartbeat_interval": int(heartbeat["interval_s"]),
            "grace_period": int(heartbeat["grace_s"]),
            "heartbeat_stale_trial_callback": optuna.storages.RetryHeartbeatStaleTrialCallback(
                max_retry=heartbeat["max_retry"]
            ),
        }
    def make() -> optuna.storages.RDBStorage:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, engine_kwargs=engine_kwargs, **kwargs)

    try:
        # the tables are created on first use: by one process at a time (module docstring)
        return _creating(url, make)
    except ImportError:
        raise StorageError(
            f"cannot open storage {safe_url(url)}: its database driver is not installed "
            "(for PostgreSQL use postgresql+psycopg://, psycopg 3 is a dependency)"
        ) from None
    except Exception as exc:
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        raise StorageError(f"cannot open storage {safe_url(url)}: {type(exc).__name__}: {reason}") from None
