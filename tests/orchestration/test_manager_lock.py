"""One manager at a time: two managers' phase transitions released at the same instant enqueue every configuration
exactly once (on PostgreSQL and on SQLite), so do two whole `run`s started together, a worker's release beside a
manager leaves each configuration queued once, and the lock is freed when its holder dies."""

from __future__ import annotations

import collections
import contextlib
import multiprocessing
import os
import signal
import time

import optuna
import pytest
from factories import tiny_spec

from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.storage.locks import LandscapeLockTimeout, landscape_lock
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr
from gcrl_hpo.storage.trial_ids import storage_trial_id

REPEATS = 50
DESIGN = 8


def _manager(url: str, dataset_dir: str, barrier, repeats: int) -> None:
    """One manager process: per repetition, wait for the other at the barrier, then advance a new landscape."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_storage(url)
    for i in range(repeats):
        spec = tiny_spec(dataset_dir, name=f"race-{i}", size=DESIGN)
        barrier.wait(timeout=120)
        advance(storage, spec)


def _trials_per_config(url: str, name: str) -> collections.Counter:
    study = optuna.load_study(study_name=f"{name}/phase-1", storage=open_storage(url, create=False))
    return collections.Counter(int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in study.get_trials(deepcopy=False))


RUN_REPEATS = 3


def _run(url: str, dataset_dir: str, artifacts: str, barrier, repeats: int) -> None:
    """One `run` per repetition, started at the same instant as the other process's, of a new landscape."""
    from gcrl_hpo.orchestration.runner import run_landscape

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for i in range(repeats):
        spec = tiny_spec(dataset_dir, name=f"runs-{i}", size=DESIGN, steps=(5, 10), members=4)
        barrier.wait(timeout=300)
        run_landscape(spec, url, artifacts, workers=1)


def test_two_runs_started_together_train_each_configuration_once(fresh_postgres_url, dataset_dir, tmp_path):
    from test_landscape_run import assert_each_config_once

    open_storage(fresh_postgres_url)
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(2)
    args = (fresh_postgres_url, str(dataset_dir), str(tmp_path / "artifacts"), barrier, RUN_REPEATS)
    runs = [context.Process(target=_run, args=args) for _ in range(2)]
    for process in runs:
        process.start()
    for process in runs:
        process.join(timeout=600)
    assert [p.exitcode for p in runs] == [0, 0]
    storage = open_storage(fresh_postgres_url, create=False)
    for i in range(RUN_REPEATS):
        # Both phases: every configuration enqueued, trained and COMPLETE exactly once, and nothing else.
        assert_each_config_once(storage, tiny_spec(dataset_dir, name=f"runs-{i}", size=DESIGN, steps=(5, 10)))


@pytest.fixture(params=["postgresql", "sqlite"])
def race_url(request, tmp_path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    return request.getfixturevalue("fresh_postgres_url")


def test_two_managers_at_the_same_instant_enqueue_each_configuration_once(race_url, dataset_dir):
    open_storage(race_url)  # the tables exist before the race: the race is about the enqueue, not table creation
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(2)
    managers = [context.Process(target=_manager, args=(race_url, str(dataset_dir), barrier, REPEATS)) for _ in range(2)]
    for process in managers:
        process.start()
    for process in managers:
        process.join(timeout=600)
    assert [p.exitcode for p in managers] == [0, 0]
    duplicated = {}
    for i in range(REPEATS):
        counts = _trials_per_config(race_url, f"race-{i}")
        assert sorted(counts) == list(range(DESIGN)), f"race-{i}: configurations {sorted(counts)}"
        if max(counts.values()) > 1:
            duplicated[f"race-{i}"] = dict(counts)
    first = dict(list(duplicated.items())[:3])
    assert duplicated == {}, f"configurations enqueued twice in {len(duplicated)} of {REPEATS} races, e.g. {first}"


def _hold(url: str, ready) -> None:
    storage = open_storage(url)
    with landscape_lock(storage, "held"):
        ready.set()
        time.sleep(600)


def test_a_second_manager_waits_and_times_out_with_a_clear_error_and_a_dead_holder_frees_the_lock(race_url):
    open_storage(race_url)
    context = multiprocessing.get_context("spawn")
    ready = context.Event()
    holder = context.Process(target=_hold, args=(race_url, ready))
    holder.start()
    try:
        assert ready.wait(timeout=120)
        storage = open_storage(race_url)
        start = time.monotonic()
        with pytest.raises(LandscapeLockTimeout, match=r"landscape 'held' .*another manager has held its lock"):
            with landscape_lock(storage, "held", wait=0.5):
                pass
        assert 0.5 <= time.monotonic() - start < 5
        with (
            landscape_lock(storage, "another landscape", wait=0.5)
            if "postgresql" in race_url
            else contextlib.nullcontext()
        ):
            pass  # PostgreSQL's locks are per landscape; SQLite's one lock file is per database
        os.kill(holder.pid, signal.SIGKILL)
        holder.join(timeout=30)
        with landscape_lock(storage, "held", wait=30):
            pass  # the server (PostgreSQL) or the kernel (SQLite's flock) released the dead holder's lock
    finally:
        if holder.is_alive():
            holder.kill()
            holder.join()


def _releaser(url: str, names: list[str], barrier) -> None:
    """A worker giving back every trial it holds, in each landscape, as a manager looks."""
    from gcrl_hpo.storage.trial_queue import release_trials

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_storage(url)
    for name in names:
        study_id = storage.get_study_id_from_name(f"{name}/phase-1")
        running = optuna.trial.TrialState.RUNNING
        held = [storage_trial_id(t) for t in storage.get_all_trials(study_id) if t.state == running]
        barrier.wait(timeout=120)
        release_trials(storage, study_id, held)


def _looker(url: str, dataset_dir: str, names: list[str], barrier) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_storage(url)
    for name in names:
        spec = tiny_spec(dataset_dir, name=name, size=DESIGN)
        barrier.wait(timeout=120)
        advance(storage, spec)


def test_a_release_beside_a_manager_leaves_each_configuration_queued_once(fresh_postgres_url, dataset_dir):
    # Without the lock around the release (FAIL, then the copy), 13 of 30 such races queued a configuration twice.
    from gcrl_hpo.storage.trial_queue import claim_waiting_trials

    race_url = fresh_postgres_url
    storage = open_storage(race_url)
    names = [f"release-{i}" for i in range(20)]
    for name in names:
        advance(storage, tiny_spec(dataset_dir, name=name, size=DESIGN))
        claim_waiting_trials(storage, storage.get_study_id_from_name(f"{name}/phase-1"), DESIGN)
    context = multiprocessing.get_context("spawn")
    barrier = context.Barrier(2)
    processes = [
        context.Process(target=_releaser, args=(race_url, names, barrier)),
        context.Process(target=_looker, args=(race_url, str(dataset_dir), names, barrier)),
    ]
    for process in processes:
        process.start()
    for process in processes:
        process.join(timeout=600)
    assert [p.exitcode for p in processes] == [0, 0]
    live = (optuna.trial.TrialState.WAITING, optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.COMPLETE)
    twice = {}
    for name in names:
        study = optuna.load_study(study_name=f"{name}/phase-1", storage=open_storage(race_url, create=False))
        counts = collections.Counter(
            int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in study.get_trials(deepcopy=False, states=live)
        )
        assert sorted(counts) == list(range(DESIGN)), f"{name}: {sorted(counts)}"
        if max(counts.values()) > 1:
            twice[name] = dict(counts)
    assert twice == {}, f"configurations queued twice in {len(twice)} of {len(names)} races"
