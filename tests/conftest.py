"""Shared fixtures: a PostgreSQL server for the whole session (see tests/postgres.py)."""

from __future__ import annotations

import itertools

import pytest
from postgres import PostgresServer, PostgresUnavailable

# the shared helpers' own asserts report their values, as the tests' do
pytest.register_assert_rewrite("closed_forms", "episodes", "lockstep", "script_module")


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


def pytest_collection_modifyitems(session, config, items):
    """The first-run tests first (stable order otherwise): in a fresh clone they compile
    into the checkout's empty cache as a new user's first run does, and every later test
    loads it (see tests/test_first_run.py)."""
    items.sort(key=lambda item: item.path.name != "test_first_run.py")


_databases = itertools.count()


@pytest.fixture
def postgres_url(postgres_server) -> str:
    """The URL of a fresh, empty database on the session's server."""
    return postgres_server.create_database(f"test_{next(_databases)}")
