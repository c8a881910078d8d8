"""Heartbeats on both backends: a stale trial is failed and retried (once, up to max_retry), a beating one is not."""

from __future__ import annotations

import time

import optuna
from factories import enqueue_configs, phase_study
from optuna.trial import TrialState

from gcrl_hpo.storage import schema
from gcrl_hpo.storage.heartbeats import HeartbeatThread, fail_stale, record_heartbeats
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.trial_queue import claim_waiting_trials

optuna.logging.set_verbosity(optuna.logging.WARNING)


def test_stale_trial_is_failed_and_retried_while_a_beating_one_is_not(storage_url):
    storage = open_storage(storage_url, heartbeat_interval=1, grace_period=4)
    study = phase_study(storage)
    enqueue_configs(study, 2)
    study_id = storage.get_study_id_from_name(study.study_name)
    dead, alive = claim_waiting_trials(storage, study_id, 2)
    storage.set_trial_user_attr(dead, "worker", "host:1")  # a partial result of the dead worker
    no_retry = open_storage(storage_url, heartbeat_interval=1, grace_period=4, max_retry=0)
    other = phase_study(no_retry, "land/phase-2")
    enqueue_configs(other, 1)
    (doomed,) = claim_waiting_trials(no_retry, no_retry.get_study_id_from_name("land/phase-2"), 1)

    # Beat once more just before the check, so a slow (contended) set-up above cannot age the claims past the grace.
    record_heartbeats(storage, [dead, alive, doomed])
    assert fail_stale(storage, study) == []  # fresh heartbeats
    with HeartbeatThread(storage, [alive]) as beating:
        assert beating.interval == 1
        time.sleep(5.6)  # SQLite's now() has 1 s resolution: comfortably past the 4 s grace period
        assert fail_stale(storage, study) == [0]
        assert fail_stale(storage, study) == []  # a trial is failed (and retried) once
        assert fail_stale(no_retry, other) == [0]
    assert beating.last_error is None

    trials = study.get_trials(deepcopy=False)
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.RUNNING, TrialState.WAITING]
    original, retry = trials[0], trials[2]
    assert retry.params == original.params and retry.distributions == original.distributions
    assert retry.user_attrs == {"config_index": 0, "seeds": [0, 1]}  # the configuration, not the dead results
    assert retry.system_attrs["failed_trial"] == 0  # Optuna's retry record (RetryHeartbeatStaleTrialCallback)
    assert schema.trial_record(retry).retried_from == 0
    other_trials = other.get_trials(deepcopy=False)
    assert [t.state for t in other_trials] == [TrialState.FAIL]  # max_retry=0: no copy
    assert storage.get_trial(doomed).state == TrialState.FAIL

    (retried,) = claim_waiting_trials(storage, study_id, 5)
    assert storage.get_trial(retried).number == 2
