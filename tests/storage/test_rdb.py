"""Storage URLs and opening the RDB (fast, clear errors, nothing modified by a failed open), on both backends."""

from __future__ import annotations

import hashlib
import multiprocessing
import pickle
import socket
import sqlite3
import time
import uuid
from pathlib import Path

import optuna
import pytest
import sqlalchemy
from factories import phase_study

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage import heartbeats, sqlite_hooks
from gcrl_hpo.storage.rdb import StorageUnreachableError, open_storage
from gcrl_hpo.storage.urls import (
    StorageUrlError,
    mask_password,
    resolve_artifact_uri,
    resolve_storage_url,
    storage_kind,
    without_password,
)

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _closed_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]  # closed again when the block ends: nothing listens there


# ---------------------------------------------------------------------------------------------------------------------
# URLs


def test_storage_url_resolution(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    default = resolve_storage_url(None)
    assert default == f"sqlite:///{tmp_path / 'gcrl-hpo-data' / 'gcrl_hpo.db'}"
    assert not (tmp_path / "gcrl-hpo-data").exists()  # resolving creates nothing; opening a storage to write does
    open_storage(None)
    assert (tmp_path / "gcrl-hpo-data" / "gcrl_hpo.db").is_file()
    monkeypatch.setenv("GCRL_HPO_STORAGE", "postgresql://u:p@db:5432/x")
    assert resolve_storage_url(None) == "postgresql+psycopg://u:p@db:5432/x"
    assert resolve_storage_url("sqlite:///rel/a.db") == f"sqlite:///{tmp_path / 'rel' / 'a.db'}"  # argument wins
    assert resolve_storage_url("sqlite:////abs/a.db") == "sqlite:////abs/a.db"
    assert resolve_storage_url("plain.db") == f"sqlite:///{tmp_path / 'plain.db'}"
    assert resolve_storage_url("postgres://h/db") == "postgresql+psycopg://h/db"
    assert storage_kind("postgresql+psycopg://h/db") == "postgresql" and storage_kind("x.db") == "sqlite"
    with pytest.raises(StorageUrlError, match="unsupported scheme 'mysql'") as info:
        resolve_storage_url("mysql://root:hunter2@h/db")
    assert "hunter2" not in str(info.value) and isinstance(info.value, GcrlHpoError)


def test_the_old_default_storage_folder_is_read_where_only_it_exists(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    monkeypatch.delenv("GCRL_HPO_ARTIFACTS", raising=False)
    (tmp_path / "storage" / "artifacts").mkdir(parents=True)
    (tmp_path / "storage" / "gcrl_hpo.db").touch()  # a landscape made before gcrl-hpo-data/ was the default
    assert resolve_storage_url(None) == f"sqlite:///{tmp_path / 'storage' / 'gcrl_hpo.db'}"
    assert resolve_artifact_uri(None) == str(tmp_path / "storage" / "artifacts")
    (tmp_path / "gcrl-hpo-data" / "artifacts").mkdir(parents=True)  # the new folder, once it exists, wins
    (tmp_path / "gcrl-hpo-data" / "gcrl_hpo.db").touch()
    assert resolve_storage_url(None) == f"sqlite:///{tmp_path / 'gcrl-hpo-data' / 'gcrl_hpo.db'}"
    assert resolve_artifact_uri(None) == str(tmp_path / "gcrl-hpo-data" / "artifacts")


def test_artifact_uri_resolution(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("GCRL_HPO_ARTIFACTS", raising=False)
    assert resolve_artifact_uri(None) == str(tmp_path / "gcrl-hpo-data" / "artifacts")
    monkeypatch.setenv("GCRL_HPO_ARTIFACTS", "s3://bucket/prefix")
    assert resolve_artifact_uri(None) == "s3://bucket/prefix"
    assert resolve_artifact_uri("arts") == str(tmp_path / "arts")
    assert resolve_artifact_uri("file:///shared/arts") == "/shared/arts"
    with pytest.raises(StorageUrlError, match="unsupported scheme"):
        resolve_artifact_uri("gs://bucket")


def test_mask_password():
    assert mask_password("postgresql+psycopg://me:s3cr@t@h:5432/db") == "postgresql+psycopg://me:***@t@h:5432/db"
    assert mask_password("postgresql://me:pw@h/db") == "postgresql://me:***@h/db"
    assert mask_password("postgresql://me@h/db") == "postgresql://me@h/db"
    assert mask_password("sqlite:////a/b.db") == "sqlite:////a/b.db"


def test_without_password_gives_a_url_that_can_be_pasted():
    assert without_password("postgresql+psycopg://gc:pw@db.example:5432/gc") == (
        "postgresql+psycopg://gc@db.example:5432/gc",
        True,
    )
    assert without_password("postgresql://gc@h/db") == ("postgresql://gc@h/db", False)
    assert without_password("sqlite:////a/b.db") == ("sqlite:////a/b.db", False)


# ---------------------------------------------------------------------------------------------------------------------
# Opening


def test_open_storage_round_trip(storage_url):
    storage = open_storage(storage_url)
    assert isinstance(storage, optuna.storages.RDBStorage)
    assert storage.heartbeat_interval == heartbeats.DEFAULT_HEARTBEAT_INTERVAL
    assert storage.grace_period == heartbeats.DEFAULT_GRACE_FACTOR * heartbeats.DEFAULT_HEARTBEAT_INTERVAL
    phase_study(storage).set_user_attr("k", [1, 2])
    again = open_storage(storage_url)
    assert optuna.load_study(study_name="land/phase-1", storage=again).user_attrs == {"k": [1, 2]}
    assert storage_kind(storage_url) == ("sqlite" if storage_url.startswith("sqlite") else "postgresql")


def test_open_storage_rejects_bad_heartbeat_settings(tmp_path):
    with pytest.raises(ValueError, match="heartbeat_interval"):
        open_storage(str(tmp_path / "a.db"), heartbeat_interval=0)
    with pytest.raises(ValueError, match="grace_period"):
        open_storage(str(tmp_path / "a.db"), heartbeat_interval=5, grace_period=5)


def test_unreachable_postgres_fails_fast_with_masked_url():
    port = _closed_port()
    url = f"postgresql://gcrl:s3cret-pw@127.0.0.1:{port}/landscapes"
    start = time.monotonic()
    with pytest.raises(StorageUnreachableError) as info:
        open_storage(url)
    assert time.monotonic() - start < 6.5
    message = str(info.value)
    assert f"postgresql+psycopg://gcrl:***@127.0.0.1:{port}/landscapes" in message
    assert "s3cret-pw" not in message
    assert "start the PostgreSQL server" in message and "GCRL_HPO_STORAGE" in message
    assert "\n" not in message and isinstance(info.value, GcrlHpoError)


def test_missing_postgres_database_is_reported(postgres_url):
    url = postgres_url.rsplit("/", 1)[0] + "/no_such_database"
    with pytest.raises(StorageUnreachableError, match="no_such_database"):
        open_storage(url)


def test_sqlite_parent_is_a_file(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    with pytest.raises(StorageUnreachableError, match="cannot create the folder") as info:
        open_storage(f"sqlite:///{blocker / 'sub' / 'gcrl_hpo.db'}")
    assert "--storage" in str(info.value)
    assert blocker.read_text() == "not a folder"


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_failed_open_modifies_nothing(tmp_path):
    text_file = tmp_path / "notes.db"
    text_file.write_text("these are my notes, not a database\n")
    before = _digest(text_file)
    with pytest.raises(StorageUnreachableError, match="not a SQLite database"):
        open_storage(str(text_file))
    assert _digest(text_file) == before

    foreign = tmp_path / "other-app.db"
    connection = sqlite3.connect(foreign)
    connection.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY, amount REAL)")
    connection.commit()
    connection.close()
    before = _digest(foreign)
    with pytest.raises(StorageUnreachableError, match="another application"):
        open_storage(str(foreign))
    assert _digest(foreign) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.db", "other-app.db"]  # no journal, no WAL files

    folder = tmp_path / "a-folder.db"
    folder.mkdir()
    with pytest.raises(StorageUnreachableError, match="is a folder"):
        open_storage(str(folder))


def test_sqlite_storage_uses_wal_and_survives_pickling(tmp_path):
    path = tmp_path / "gcrl_hpo.db"
    storage = open_storage(str(path))
    phase_study(storage)
    assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    clone = pickle.loads(pickle.dumps(storage))
    assert sqlalchemy.event.contains(clone.engine, "begin", sqlite_hooks.sqlite_on_begin)
    assert clone.get_study_id_from_name("land/phase-1") == storage.get_study_id_from_name("land/phase-1")


_WRITER = """
import sys
import optuna
from gcrl_hpo.storage.rdb import open_storage
study = optuna.load_study(study_name="land/phase-1", storage=open_storage(sys.argv[1]))
for i in range(60):
    study.set_user_attr(f"attr-{i}", "x" * 4000)
"""


def test_reopening_a_sqlite_storage_in_use_keeps_it_readable(tmp_path):
    """A process that opens the storage again while its own connections are open must not drop its SQLite locks:
    otherwise another process that writes and exits deletes the WAL under them ("database disk image is malformed")."""
    import subprocess
    import sys

    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    storage = open_storage(url)
    phase_study(storage)
    assert optuna.load_study(study_name="land/phase-1", storage=storage).user_attrs == {}  # a pooled connection
    for _ in range(2):
        open_storage(url)  # checks the file again while the connections above are open
        subprocess.run([sys.executable, "-c", _WRITER, url], check=True, timeout=120)
        again = open_storage(url)
        attrs = optuna.load_study(study_name="land/phase-1", storage=again).user_attrs
        assert attrs["attr-59"] == "x" * 4000
    assert sqlite3.connect(tmp_path / "gcrl_hpo.db").execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def _open_at_once(urls: list[str], barrier, create: bool, results) -> None:
    from gcrl_hpo.storage.rdb import StorageMissingError

    for url in urls:
        barrier.wait(timeout=120)
        deadline = time.monotonic() + 60
        while True:
            try:
                open_storage(url, create=create)
                break
            except StorageMissingError:  # a reader before the creator made the tables: look again
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.01)
    results.put(create)


def test_a_new_postgres_storage_opened_by_creators_and_readers_at_once_opens_for_all(postgres_server):
    from postgres import postgres_admin

    names = [f"race_{uuid.uuid4().hex[:8]}" for _ in range(8)]
    with postgres_admin(postgres_server) as connection:
        for name in names:
            connection.execute(f'CREATE DATABASE "{name}"')
    urls = [f"postgresql+psycopg://postgres@127.0.0.1:{postgres_server}/{name}" for name in names]
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(4), context.Queue()
    processes = [
        context.Process(target=_open_at_once, args=(urls, barrier, create, results))
        for create in (True, True, False, False)
    ]
    for process in processes:
        process.start()
    for process in processes:
        process.join(timeout=300)
    assert [p.exitcode for p in processes] == [0, 0, 0, 0]
    assert sorted(results.get(timeout=5) for _ in processes) == [False, False, True, True]
