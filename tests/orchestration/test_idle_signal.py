"""A stop signal that reaches an idle worker in the middle of a storage call stops it cleanly: the storage raises the
stop after the call (storage/interruption.py), never inside the database driver, where psycopg turns it into a failed
query and Optuna into a ``StorageInternalError`` (5 of 60 signals did, before)."""

from __future__ import annotations

import collections
import os
import random
import signal
import threading
import time

import pytest
from factories import tiny_spec

from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.orchestration.stopping import StopRequest, WorkerStopped, stop_on_signals
from gcrl_hpo.orchestration.worker import WorkerContext, run_worker
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.trial_queue import claim_waiting_trials

REPEATS = 50


def test_a_signal_to_an_idle_worker_mid_query_stops_it_with_no_storage_error(fresh_postgres_url, dataset_dir, tmp_path):
    spec = tiny_spec(dataset_dir, name="idle", steps=(100_000, 100_010))
    storage = open_storage(fresh_postgres_url)
    advance(storage, spec)
    # Every trial is held by "another worker": this one polls the storage in a tight loop, waiting for work.
    claim_waiting_trials(storage, storage.get_study_id_from_name("idle/phase-1"), spec.design.size)
    store = open_artifact_store(str(tmp_path / "art"))
    outcomes: collections.Counter[str] = collections.Counter()
    main = threading.main_thread().ident
    rng = random.Random(0)
    for _ in range(REPEATS):
        stop = StopRequest()
        ctx = WorkerContext(storage, store, stop=stop)
        timer = threading.Timer(rng.uniform(0.01, 0.2), signal.pthread_kill, (main, signal.SIGTERM))
        with stop_on_signals(stop=stop):
            timer.start()
            try:
                run_worker(ctx, spec.name, poll_seconds=0)
            except WorkerStopped:
                outcomes["stopped"] += 1
            except Exception as err:  # noqa: BLE001 - counted: what the test is about
                outcomes[f"{type(err).__name__}: {err}"[:200]] += 1
            timer.join()
        assert storage.get_study_id_from_name("idle/phase-1") >= 0  # the storage is still usable
    assert outcomes == {"stopped": REPEATS}


def test_a_signal_during_an_outage_stops_at_the_next_retry_not_at_its_bound(restartable_postgres):
    cluster, url = restartable_postgres
    storage = open_storage(url, outage_seconds=120)
    storage.get_all_studies()
    cluster.stop()
    stop = StopRequest()
    timer = threading.Timer(2.0, signal.pthread_kill, (threading.main_thread().ident, signal.SIGTERM))
    with stop_on_signals(stop=stop):
        timer.start()
        start = time.monotonic()
        with pytest.raises(WorkerStopped):
            storage.get_all_studies()  # riding out the outage, for up to 120 s
        elapsed = time.monotonic() - start
        timer.join()
    assert 1.5 < elapsed < 10.0, f"stopped {elapsed:.1f} s into the outage"


def test_ctrl_c_stops_like_sigterm_and_a_second_ctrl_c_interrupts_at_once():
    before = signal.getsignal(signal.SIGINT)
    stop = StopRequest()
    with stop_on_signals(stop=stop), stop.deferred():  # e.g. training: the first Ctrl-C is noticed at a boundary
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert stop.requested and stop.error().exit_code == 130
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
    assert signal.getsignal(signal.SIGINT) is before


def test_a_signal_the_process_ignores_stays_ignored():
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        stop = StopRequest()
        with stop_on_signals(stop=stop):
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) == stop._on_signal
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.05)
            assert not stop.requested
    finally:
        signal.signal(signal.SIGHUP, before)
