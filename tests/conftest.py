"""Shared fixtures: a PostgreSQL server for the whole session (see tests/postgres.py)."""

from __future__ import annotations

import itertools

import pytest
from postgres import PostgresServer, PostgresUnavailable


@pytest.fixture(scope="session")
def postgres_server():
    """A PostgreSQL server on 127.0.0.1, started on first use and stopped at the end of
    the session, also when tests fail. Skipped only when not root and not installed."""
    try:
        server = PostgresServer()
    except PostgresUnavailable as exc:
        pytest.skip(str(exc))
    try:
        server.start()
        yield server
    finally:
        server.stop()


_databases = itertools.count()


@pytest.fixture
def postgres_url(postgres_server) -> str:
    """The URL of a fresh, empty database on the session's server."""
    return postgres_server.create_database(f"test_{next(_databases)}")
