"""Shared test fixtures: synthetic compact datasets (no simulator); SIGINT as in a terminal; one intra-op thread;
the terminal width of a test process that pytest-xdist started, as in one it did not."""

from __future__ import annotations

import importlib.util
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from gcrl_hpo.data.dataset import GoalDataset

os.environ.setdefault("MUJOCO_GL", "egl")
# pytest-xdist starts its test processes with COLUMNS=80. Rich fixes a console's width when COLUMNS is set as the
# console is made (at import), so the CLI tests' own COLUMNS would be ignored and their tables folded at 80 columns.
if "PYTEST_XDIST_WORKER" in os.environ:
    os.environ.pop("COLUMNS", None)

# A test run started in the background (`make test &`) ignores SIGINT, one under `nohup` SIGHUP, and every process it
# starts inherits that (gcrl-hpo leaves an ignored signal ignored): the Ctrl-C and SIGHUP tests and submitit's local
# cancel (a SIGINT to its controller) would hang or fail. The tests stop processes as a terminal would, so both
# signals get their defaults back here.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN:
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


@pytest.fixture(autouse=True, scope="session")
def _one_intra_op_thread():
    """The test process computes with one intra-op thread. Its networks are tiny, and the suite often runs beside
    processes of its own (workers, servers) or others: two OpenMP threads on two busy cores stall on every hand-off
    (a 64-wide GCIVL step measured 86 ms with two threads and 31 ms with one, beside a benchmark). The processes the
    tests start choose their own threads, as in use."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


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
# PostgreSQL: a throwaway cluster for the storage tests (tests/postgres.py).

import uuid  # noqa: E402

from postgres import PostgresCluster, postgres_admin  # noqa: E402


@pytest.fixture(scope="session")
def postgres_server():
    """A running throwaway PostgreSQL cluster: yields its port; stopped and deleted at the end of the session."""
    cluster = PostgresCluster()
    try:
        cluster.start()
        yield cluster.port
    finally:
        cluster.remove()


@pytest.fixture(scope="session")
def postgres_url(postgres_server):
    """``postgresql+psycopg://postgres@127.0.0.1:<port>/gcrl_hpo_test``: a database on the throwaway cluster."""
    with postgres_admin(postgres_server) as connection:
        connection.execute("CREATE DATABASE gcrl_hpo_test")
    return f"postgresql+psycopg://postgres@127.0.0.1:{postgres_server}/gcrl_hpo_test"


@pytest.fixture
def fresh_postgres_url(postgres_server):
    """A new, empty database for one test (dropped afterwards, closing any connections left open)."""
    name = f"t_{uuid.uuid4().hex[:12]}"
    with postgres_admin(postgres_server) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    yield f"postgresql+psycopg://postgres@127.0.0.1:{postgres_server}/{name}"
    with postgres_admin(postgres_server) as connection:
        connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture
def restartable_postgres():
    """``(cluster, url)``: a PostgreSQL cluster of this test's own, which it may stop and start (a database restart
    disturbs no other test), and the URL of its database ``outage``, with a password (trust auth ignores it)."""
    cluster = PostgresCluster()
    cluster.start()
    with postgres_admin(cluster.port) as connection:
        connection.execute("CREATE DATABASE outage")
    try:
        yield cluster, f"postgresql+psycopg://postgres:s3cret@127.0.0.1:{cluster.port}/outage"
    finally:
        cluster.remove()
