"""Shared test fixtures: synthetic compact datasets (fast, no simulator)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from gcrl_hpo.data.dataset import GoalDataset

os.environ.setdefault("MUJOCO_GL", "egl")


def _load_bench(name: str):
    path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def load_bench():
    """``load_bench(name)``: the module ``bench/<name>.py`` (benchmarks are scripts, not a package), for tests of their
    number-producing helpers."""
    return _load_bench


def synthetic_goal_dataset(
    obs_dim: int = 4, action_dim: int = 2, episodes: int = 4, length: int = 50, seed: int = 0
) -> GoalDataset:
    """A compact-form dataset of random-walk trajectories (OGBench's terminals/valids conventions)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=0.1, size=(episodes, length, obs_dim)).astype(np.float32)
    observations = np.cumsum(steps, axis=1).reshape(-1, obs_dim)
    actions = np.clip(rng.normal(size=(episodes * length, action_dim)), -1, 1).astype(np.float32)
    last = np.zeros((episodes, length), dtype=np.float32)
    last[:, -1] = 1
    last = last.reshape(-1)
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1.0).astype(np.float32)
    return GoalDataset(observations, actions, terminals, 1.0 - last, source="synthetic")


@pytest.fixture
def goal_dataset_factory():
    return synthetic_goal_dataset


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory):
    """A tiny generated ``pointmaze-medium-navigate-v0`` dataset (3 episodes of 200 steps, seed 0, with its
    validation file): the shared read-only data of the modules that train small landscapes (a module with other needs
    defines its own ``dataset_dir``)."""
    from gcrl_hpo.data.generation import generate_dataset

    directory = tmp_path_factory.mktemp("pointmaze-tiny")
    generate_dataset("pointmaze-medium-navigate-v0", episodes=3, dataset_dir=directory, max_episode_steps=200)
    return directory


# ---------------------------------------------------------------------------------------------------------------------
# PostgreSQL: a throwaway cluster for the storage tests (initdb + pg_ctl on a free loopback port, trust auth).

import glob  # noqa: E402
import shutil  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import uuid  # noqa: E402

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


def _postgres_admin(port: int):
    import psycopg

    return psycopg.connect(host="127.0.0.1", port=port, user="postgres", dbname="postgres", autocommit=True)


@pytest.fixture(scope="session")
def postgres_server():
    """A running throwaway PostgreSQL cluster: yields its port; stopped and deleted at the end of the session."""
    initdb, pg_ctl = _postgres_binary("initdb"), _postgres_binary("pg_ctl")
    if initdb is None or pg_ctl is None:
        _postgres_unavailable("initdb and pg_ctl were not found on PATH or in /usr/lib/postgresql/*/bin")
    root = tempfile.mkdtemp(prefix="gcrl-hpo-pg-")
    if os.geteuid() == 0:
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            shutil.rmtree(root, ignore_errors=True)
            _postgres_unavailable("running as root, but there is no 'postgres' OS user to run the server as")
        os.chown(root, user.pw_uid, user.pw_gid)
    data, log = os.path.join(root, "data"), os.path.join(root, "server.log")
    port = _free_port()
    started = False
    try:
        result = _run_as_postgres([initdb, "-D", data, "-U", "postgres", "--auth=trust", "-E", "UTF8", "-N"], root)
        if result.returncode != 0:
            pytest.fail(f"initdb failed:\n{result.stdout}\n{result.stderr}", pytrace=False)
        options = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off -c full_page_writes=off"
        result = _run_as_postgres([pg_ctl, "-D", data, "-o", options, "-l", log, "-w", "-t", "60", "start"], root)
        if result.returncode != 0:
            server_log = Path(log).read_text(errors="replace") if os.path.exists(log) else ""
            pytest.fail(f"pg_ctl start failed:\n{result.stdout}\n{result.stderr}\n{server_log}", pytrace=False)
        started = True
        yield port
    finally:
        if started:
            _run_as_postgres([pg_ctl, "-D", data, "-m", "fast", "-w", "stop"], root)
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres_url(postgres_server):
    """``postgresql+psycopg://postgres@127.0.0.1:<port>/gcrl_hpo_test``: a database on the throwaway cluster."""
    with _postgres_admin(postgres_server) as connection:
        connection.execute("CREATE DATABASE gcrl_hpo_test")
    return f"postgresql+psycopg://postgres@127.0.0.1:{postgres_server}/gcrl_hpo_test"


@pytest.fixture
def fresh_postgres_url(postgres_server):
    """A new, empty database for one test (dropped afterwards, closing any connections left open)."""
    name = f"t_{uuid.uuid4().hex[:12]}"
    with _postgres_admin(postgres_server) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    yield f"postgresql+psycopg://postgres@127.0.0.1:{postgres_server}/{name}"
    with _postgres_admin(postgres_server) as connection:
        connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
