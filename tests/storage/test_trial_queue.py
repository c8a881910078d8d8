"""The multi-worker trial queue on both backends: exclusive claims, grouped claims, release, and what a copy keeps."""

from __future__ import annotations

import collections
import multiprocessing

import optuna
import pytest
from factories import enqueue_configs, phase_study
from optuna.trial import TrialState

from gcrl_hpo.storage import schema, trial_copies
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema.attributes import RELEASED_FROM_ATTR
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.trial_queue import RELEASED_ATTR, claim_waiting_trials, release_trials

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _claim_worker(url: str, barrier, results) -> None:
    storage = open_storage(url)
    study_id = storage.get_study_id_from_name("land/phase-1")
    barrier.wait(timeout=60)
    claimed: list[int] = []
    batches = 0
    while True:
        batch = claim_waiting_trials(storage, study_id, 3)
        if not batch:
            break
        assert len(batch) <= 3
        claimed.extend(batch)
        batches += 1
    results.put((claimed, batches))


def test_concurrent_workers_claim_each_trial_exactly_once(storage_url):
    storage = open_storage(storage_url)
    study = phase_study(storage)
    enqueue_configs(study, 20)
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(4), context.Queue()
    workers = [context.Process(target=_claim_worker, args=(storage_url, barrier, results)) for _ in range(4)]
    for worker in workers:
        worker.start()
    outcomes = [results.get(timeout=120) for _ in workers]
    for worker in workers:
        worker.join(timeout=60)
        assert worker.exitcode == 0
    claimed = [trial_id for ids, _ in outcomes for trial_id in ids]
    counts = collections.Counter(claimed)
    trials = study.get_trials(deepcopy=False)
    assert len(trials) == 20  # nothing was created
    assert sorted(counts) == sorted(storage_trial_id(t) for t in trials)
    assert set(counts.values()) == {1}
    assert all(t.state == TrialState.RUNNING for t in trials)


def test_claim_never_creates_trials(storage_url):
    storage = open_storage(storage_url)
    study = phase_study(storage)
    study_id = storage.get_study_id_from_name(study.study_name)
    assert claim_waiting_trials(storage, study_id, 5) == []
    enqueue_configs(study, 4)
    first = claim_waiting_trials(storage, study_id, 3)
    assert [storage.get_trial(t).number for t in first] == [0, 1, 2]
    assert len(claim_waiting_trials(storage, study_id, 3)) == 1
    assert claim_waiting_trials(storage, study_id, 3) == []
    assert claim_waiting_trials(storage, study_id, 0) == []
    assert len(study.trials) == 4
    claimed = storage.get_trial(first[0])
    assert claimed.params == pytest.approx(study.trials[0].params)  # the enqueued params are on the trial
    assert claimed.user_attrs == {"config_index": 0, "seeds": [0, 1]}


def test_a_grouped_claim_takes_only_trials_of_the_first_claimed_trials_group(storage_url):
    storage = open_storage(storage_url)
    study = phase_study(storage)
    study_id = storage.get_study_id_from_name(study.study_name)
    enqueue_configs(study, 6)

    def parity(trial):  # configurations 0, 2, 4 share a shape; 1, 3, 5 another
        return trial.user_attrs["config_index"] % 2

    first = claim_waiting_trials(storage, study_id, 5, group=parity)
    assert [storage.get_trial(t).user_attrs["config_index"] for t in first] == [0, 2, 4]
    second = claim_waiting_trials(storage, study_id, 2, group=parity)
    assert [storage.get_trial(t).user_attrs["config_index"] for t in second] == [1, 3]
    third = claim_waiting_trials(storage, study_id, 2, group=parity)
    assert [storage.get_trial(t).user_attrs["config_index"] for t in third] == [5]
    assert claim_waiting_trials(storage, study_id, 2, group=parity) == []


def test_release_puts_the_configuration_back(storage_url, tmp_path):
    storage = open_storage(storage_url)
    study = phase_study(storage)
    enqueue_configs(study, 3)
    study_id = storage.get_study_id_from_name(study.study_name)
    first, second, third = claim_waiting_trials(storage, study_id, 3)
    storage.set_trial_user_attr(first, "worker", "host:42")
    storage.set_trial_system_attr(first, "artifacts:abc", '{"artifact_id": "abc"}')
    storage.set_trial_state_values(third, TrialState.COMPLETE, [0.5])

    copies = release_trials(storage, study_id, [first, third], reason="Ctrl-C")
    assert len(copies) == 1  # the COMPLETE trial stays as it is
    released, copy = storage.get_trial(first), storage.get_trial(copies[0])
    assert released.state == TrialState.FAIL
    assert released.user_attrs[RELEASED_ATTR] == {"reason": "Ctrl-C"}
    assert schema.trial_record(released).released
    assert copy.state == TrialState.WAITING and copy.number == 3
    assert copy.params == released.params and copy.distributions == released.distributions
    assert copy.user_attrs == {"config_index": 0, "seeds": [0, 1]}
    assert copy.system_attrs[RELEASED_FROM_ATTR] == 0 and "artifacts:abc" not in copy.system_attrs
    assert schema.trial_record(copy).released_from == 0
    assert storage.get_trial(third).state == TrialState.COMPLETE

    assert release_trials(storage, study_id, [first]) == []  # already given back: not queued twice
    assert claim_waiting_trials(storage, study_id, 5) == [copies[0]]
    assert [t.state for t in study.get_trials(deepcopy=False)] == [
        TrialState.FAIL,
        TrialState.RUNNING,
        TrialState.COMPLETE,
        TrialState.RUNNING,
    ]
    assert storage.get_trial(second).state == TrialState.RUNNING


def test_copies_drop_exactly_the_schema_result_attrs():
    assert set(trial_copies._RESULT_USER_ATTRS) == set(schema.RESULT_ATTRS)
    assert not set(schema.CONFIG_ATTRS) & set(schema.RESULT_ATTRS)
