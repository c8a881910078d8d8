"""A throwaway PostgreSQL cluster for the tests (initdb + pg_ctl on a free loopback port, trust auth) that a test can
also stop and start again. Import it as ``from postgres import PostgresCluster`` (``tests/`` is on the import path)."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest

POSTGRES_INSTALL_HINT = "apt-get update && apt-get install -y postgresql"


def _postgres_binary(name: str) -> str | None:
    """``name`` (initdb, pg_ctl) on PATH, else from the newest /usr/lib/postgresql/<version>/bin."""
    found = shutil.which(name)
    if found:
        return found
    candidates = glob.glob(f"/usr/lib/postgresql/*/bin/{name}")

    def version(path: str) -> tuple[int, ...]:
        text = Path(path).parent.parent.name
        return tuple(int(part) for part in text.split(".") if part.isdigit())

    return max(candidates, key=version) if candidates else None


def _postgres_unavailable(reason: str) -> None:
    """Fail loudly on CI (which installs PostgreSQL), skip elsewhere with the install command."""
    message = f"PostgreSQL tests need a local PostgreSQL server: {reason}. Install it with: {POSTGRES_INSTALL_HINT}"
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(message, pytrace=False)
    pytest.skip(message)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _run_as_postgres(command: list[str], cwd: str) -> subprocess.CompletedProcess:
    """Run a server command as the ``postgres`` OS user when we are root (the server refuses to run as root)."""
    if os.geteuid() == 0:
        command = ["runuser", "-u", "postgres", "--", *command]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=120)


def postgres_admin(port: int):
    import psycopg

    return psycopg.connect(host="127.0.0.1", port=port, user="postgres", dbname="postgres", autocommit=True)


class PostgresCluster:
    """A throwaway PostgreSQL cluster in a temporary folder, on a free loopback port, that a test can stop and start
    again (on the same port, with the same data): a database restart, for real."""

    def __init__(self) -> None:
        self.initdb, self.pg_ctl = _postgres_binary("initdb"), _postgres_binary("pg_ctl")
        if self.initdb is None or self.pg_ctl is None:
            _postgres_unavailable("initdb and pg_ctl were not found on PATH or in /usr/lib/postgresql/*/bin")
        self.root = tempfile.mkdtemp(prefix="gcrl-hpo-pg-")
        if os.geteuid() == 0:
            import pwd

            try:
                user = pwd.getpwnam("postgres")
            except KeyError:
                shutil.rmtree(self.root, ignore_errors=True)
                _postgres_unavailable("running as root, but there is no 'postgres' OS user to run the server as")
            os.chown(self.root, user.pw_uid, user.pw_gid)
        self.data, self.log = os.path.join(self.root, "data"), os.path.join(self.root, "server.log")
        self.port = _free_port()
        self.running = False
        result = _run_as_postgres(
            [self.initdb, "-D", self.data, "-U", "postgres", "--auth=trust", "-E", "UTF8", "-N"], self.root
        )
        if result.returncode != 0:
            self.remove()
            pytest.fail(f"initdb failed:\n{result.stdout}\n{result.stderr}", pytrace=False)

    def start(self) -> None:
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off -c full_page_writes=off"
        command = [self.pg_ctl, "-D", self.data, "-o", options, "-l", self.log, "-w", "-t", "60", "start"]
        result = _run_as_postgres(command, self.root)
        if result.returncode != 0:
            server_log = Path(self.log).read_text(errors="replace") if os.path.exists(self.log) else ""
            pytest.fail(f"pg_ctl start failed:\n{result.stdout}\n{result.stderr}\n{server_log}", pytrace=False)
        self.running = True

    def stop(self) -> None:
        """A fast shutdown: open connections are terminated, as in a restart or a failover."""
        _run_as_postgres([self.pg_ctl, "-D", self.data, "-m", "fast", "-w", "stop"], self.root)
        self.running = False

    def remove(self) -> None:
        if self.running:
            self.stop()
        shutil.rmtree(self.root, ignore_errors=True)
