"""A throwaway PostgreSQL server for the tests (Debian's ``postgresql`` package).

The server listens on 127.0.0.1 at a free port, with its data directory and socket
under a temporary folder, ``fsync`` off and trust authentication. As root (CI),
``initdb`` and ``pg_ctl`` refuse to run, so they run as the ``postgres`` user through
``runuser -u postgres --``; a missing package is installed with apt-get. Not root and
not installed: the tests that need it are skipped.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path


class PostgresUnavailable(RuntimeError):
    """No server can be started here (the reason is the message)."""


def _pg_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[-3]))
    return Path(found[-1]).parent if found else None


def _install() -> Path:
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    cmd = ["apt-get", "install", "-y", "-q", "--no-install-recommends", "postgresql"]
    if subprocess.run(cmd, env=env, capture_output=True).returncode != 0:
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, check=False)
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise PostgresUnavailable(f"apt-get install postgresql failed: {done.stderr.strip()[-500:]}")
    found = _pg_bin()
    if found is None:
        raise PostgresUnavailable("apt-get installed postgresql, but no /usr/lib/postgresql/*/bin/initdb")
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """Start with :meth:`start`, stop with :meth:`stop` (idempotent; also after failures)."""

    def __init__(self):
        self.root = os.geteuid() == 0
        self.bin = _pg_bin()
        if self.bin is None:
            if not self.root:
                raise PostgresUnavailable(
                    "PostgreSQL is not installed (apt-get install postgresql) and installing it needs root"
                )
            self.bin = _install()
        self.port = _free_port()
        self.tmp = Path(tempfile.mkdtemp(prefix="meso_gym_pg_"))
        self.data = self.tmp / "data"
        self.started = False

    def _run(self, *args: str) -> subprocess.CompletedProcess:
        cmd = [str(self.bin / args[0]), *args[1:]]
        if self.root:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)

    def start(self) -> PostgresServer:
        self.data.mkdir()
        if self.root:
            os.chmod(self.tmp, 0o755)
            shutil.chown(self.data, "postgres", "postgres")
        os.chmod(self.data, 0o700)
        done = self._run(
            "initdb", "-D", str(self.data), "-U", "postgres", "--auth=trust", "--no-sync", "-E", "UTF8"
        )
        if done.returncode != 0:
            raise PostgresUnavailable(f"initdb failed: {done.stderr.strip()[-500:]}")
        opts = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.data} -c fsync=off"
        done = self._run(
            "pg_ctl",
            "-D",
            str(self.data),
            "-w",
            "-t",
            "30",
            "-l",
            str(self.data / "server.log"),
            "-o",
            opts,
            "start",
        )
        if done.returncode != 0:
            log = (self.data / "server.log").read_text() if (self.data / "server.log").exists() else ""
            raise PostgresUnavailable(f"pg_ctl start failed: {done.stderr.strip()[-300:]} {log[-300:]}")
        self.started = True
        return self

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """A new empty database; returns its URL."""
        import psycopg

        with psycopg.connect(
            f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres", autocommit=True
        ) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        if self.started:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
            self.started = False
        shutil.rmtree(self.tmp, ignore_errors=True)
