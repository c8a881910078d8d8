"""Storage outages: a storage call (and taking a landscape's lock) rides out a real PostgreSQL restart, gives up past
its bound with the driver's own error and the masked URL, and never retries a real error; a deleted SQLite file is an
error, never a new storage."""

from __future__ import annotations

import logging
import threading
import time

import optuna
import pytest
import sqlalchemy
import sqlalchemy.exc

from gcrl_hpo.storage.heartbeats import HeartbeatThread
from gcrl_hpo.storage.locks import landscape_lock
from gcrl_hpo.storage.outages import StorageOutageError, cause_text, is_outage
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.trial_ids import storage_trial_id


def test_a_storage_call_rides_out_a_database_restart(restartable_postgres, caplog):
    cluster, url = restartable_postgres
    storage = open_storage(url)
    optuna.create_study(study_name="weather", storage=storage)
    cluster.stop()
    restart = threading.Timer(6.0, cluster.start)
    restart.start()
    start = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="gcrl_hpo.storage"):
        names = [study.study_name for study in storage.get_all_studies()]
    restart.join()
    assert names == ["weather"]
    assert time.monotonic() - start >= 5.0
    text = caplog.text
    assert "unreachable" in text and "is back after" in text
    assert "s3cret" not in text and "postgres:***@" in text
    assert "An exception is raised during the commit" not in text


def test_past_its_bound_a_call_fails_naming_the_driver_error_and_the_masked_url(restartable_postgres):
    cluster, url = restartable_postgres
    storage = open_storage(url, outage_seconds=3)
    optuna.create_study(study_name="weather", storage=storage)
    cluster.stop()
    start = time.monotonic()
    with pytest.raises(StorageOutageError) as caught:
        storage.get_all_studies()
    elapsed = time.monotonic() - start
    message = str(caught.value)
    assert 1.0 <= elapsed < 15.0
    assert "postgres:***@127.0.0.1" in message and "s3cret" not in message
    assert "stayed unreachable" in message and "get_all_studies tried" in message
    assert "connection" in message.lower()  # the driver's words (refused / failed), not Optuna's wrapper
    assert caught.value.exit_code == 75


def test_a_real_error_is_raised_at_once_not_retried(tmp_path):
    storage = open_storage(f"sqlite:///{tmp_path / 'gcrl_hpo.db'}")
    start = time.monotonic()
    with pytest.raises(KeyError):
        storage.get_study_id_from_name("no such study")
    assert time.monotonic() - start < 1.0


def test_a_deleted_sqlite_file_is_an_error_and_is_not_created_again(tmp_path):
    path = tmp_path / "gcrl_hpo.db"
    storage = open_storage(f"sqlite:///{path}")
    optuna.create_study(study_name="kept", storage=storage)
    storage.get_all_studies()  # a pooled connection holds the file open: it must not go on writing into it unseen
    for leftover in tmp_path.glob("gcrl_hpo.db*"):
        leftover.unlink()
    start = time.monotonic()
    with pytest.raises((sqlalchemy.exc.OperationalError, optuna.exceptions.StorageInternalError)) as caught:
        storage.get_all_studies()
    assert time.monotonic() - start < 1.0  # not an outage: no retries
    assert "unable to open database file" in cause_text(caught.value)
    assert not is_outage(caught.value)
    assert not path.exists()


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")
def test_a_heartbeat_failure_names_the_real_cause(restartable_postgres, caplog):
    cluster, url = restartable_postgres
    storage = open_storage(url, outage_seconds=0)
    study = optuna.create_study(study_name="beats", storage=storage)
    trial = study.ask()
    cluster.stop()
    with caplog.at_level(logging.WARNING, logger="gcrl_hpo.storage"):
        beats = HeartbeatThread(storage, [storage_trial_id(trial)], interval=60)
        beats._beat()
    assert "heartbeat failed" in caplog.text
    assert "An exception is raised during the commit" not in caplog.text
    assert "connection" in caplog.text.lower()


def test_taking_a_landscape_lock_rides_out_a_database_restart(restartable_postgres, caplog):
    cluster, url = restartable_postgres
    storage = open_storage(url)
    cluster.stop()
    restart = threading.Timer(4.0, cluster.start)
    restart.start()
    start = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="gcrl_hpo.storage"):
        with landscape_lock(storage, "tiny"):
            waited = time.monotonic() - start
            with storage.engine.connect() as other:  # the lock is held by a session of this process
                held = other.execute(sqlalchemy.text("SELECT count(*) FROM pg_locks WHERE locktype = 'advisory'"))
                assert held.scalar() == 1
    restart.join()
    assert waited >= 3.0
    assert "taking landscape 'tiny'" in caplog.text and "is back after" in caplog.text


def test_past_its_bound_taking_the_lock_fails_with_an_outage_error(restartable_postgres):
    cluster, url = restartable_postgres
    storage = open_storage(url, outage_seconds=2)
    cluster.stop()
    with pytest.raises(StorageOutageError, match="taking landscape 'tiny'"):
        with landscape_lock(storage, "tiny"):
            pass
