"""The multi-worker trial queue: claiming WAITING trials, and giving claimed ones back.

Workers never call ``study.ask()``: the design's points are enqueued as WAITING trials and a worker *claims* them
(:func:`claim_waiting_trials`), so no worker ever invents a point (QMCSampler would) and each configuration is trained
by exactly one worker at a time. A worker stopped with Ctrl-C gives its trials back at once (:func:`release_trials`).
The details, and what the trials look like afterwards, are in ``storage/SCHEMA.md``.

Why a claim is exclusive: Optuna's ``RDBStorage.set_trial_state_values(trial_id, RUNNING)`` reads the trial with
``SELECT … FOR UPDATE`` and returns ``False`` unless the trial is still WAITING (and raises
``UpdateFinishedTrialError`` when it is already finished), all inside one transaction. On PostgreSQL the row lock makes
every concurrent claimant wait for the winner's commit and then see RUNNING, so exactly one gets ``True``. SQLite
ignores ``FOR UPDATE``, and Python's sqlite3 driver opens its transaction only at the first write, so two processes
could both read WAITING and both "win"; :func:`~gcrl_hpo.storage.rdb.open_storage` therefore makes every SQLite
transaction ``BEGIN IMMEDIATE`` (the write lock is taken before the read), which gives SQLite the same
read-check-write atomicity.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Hashable, Iterable

import optuna
from optuna.exceptions import UpdateFinishedTrialError
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.storage.heartbeats import heartbeat_enabled
from gcrl_hpo.storage.locks import study_lock
from gcrl_hpo.storage.outages import cause_text
from gcrl_hpo.storage.schema.attributes import RELEASED_FROM_ATTR, TrialAttr
from gcrl_hpo.storage.trial_copies import config_user_attrs, copyable_system_attrs
from gcrl_hpo.storage.trial_ids import storage_trial_id

__all__ = ["RELEASED_ATTR", "claim_waiting_trials", "release_trials"]

_logger = logging.getLogger(__name__)

#: Trial user attribute set on a trial given back by :func:`release_trials` (then FAIL).
RELEASED_ATTR = TrialAttr.RELEASED


def claim_waiting_trials(
    storage: BaseStorage,
    study_id: int,
    max_trials: int,
    group: Callable[[FrozenTrial], Hashable] | None = None,
) -> list[int]:
    """Move up to ``max_trials`` WAITING trials of the study to RUNNING for this worker; return their trial ids.

    Trials are tried in trial-number order. Each claim goes through ``storage.set_trial_state_values(trial_id,
    RUNNING)``, which succeeds for exactly one of any number of concurrent claimants (see the module docstring); a lost
    race (``False``, or ``UpdateFinishedTrialError`` when the trial finished meanwhile) moves on to the next WAITING
    trial. No trial is ever created: an empty list means nothing waits.

    A heartbeat is recorded for a trial just *before* the claim as well as after it, so a worker killed between the
    two still leaves a trial that :func:`fail_stale` will return to the queue (Optuna never fails a RUNNING trial
    that has no heartbeat at all). If the claim is interrupted (Ctrl-C), the trials already claimed are released.

    With ``group`` (a function of a WAITING trial), only trials whose ``group(trial)`` equals the first claimed
    trial's are claimed: a worker's batch then holds only configurations that can train as one model (e.g. of one
    network shape); the others stay WAITING for the next claim.
    """
    if max_trials < 1:
        return []
    heartbeat = heartbeat_enabled(storage)
    claimed: list[int] = []
    first_key: Hashable = None
    try:
        for trial in storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.WAITING,)):
            if len(claimed) >= max_trials:
                break
            key = group(trial) if group is not None else None
            if claimed and key != first_key:
                continue
            trial_id = storage_trial_id(trial)
            if heartbeat:
                storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
            try:
                if not storage.set_trial_state_values(trial_id, TrialState.RUNNING):
                    continue
            except UpdateFinishedTrialError:
                continue
            if not claimed:
                first_key = key
            claimed.append(trial_id)
            if heartbeat:
                storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
    except BaseException:
        if claimed:
            try:
                release_trials(storage, study_id, claimed, reason="claim interrupted")
            except Exception as err:  # noqa: BLE001 - the original error matters more; fail_stale recovers them
                _logger.warning("could not release %d claimed trials: %s", len(claimed), cause_text(err))
        raise
    return claimed


def release_trials(
    storage: BaseStorage, study_id: int, trial_ids: Iterable[int], reason: str = "released by its worker"
) -> list[int]:
    """Give claimed RUNNING trials back to the queue (e.g. on Ctrl-C); return the trial ids of the WAITING copies.

    Optuna has no RUNNING → WAITING transition, so each trial is marked (user attribute ``released`` =
    ``{"reason": ...}``), set to FAIL, and a WAITING copy is enqueued with the same params, distributions,
    configuration attributes and latest training snapshot (``snapshot``, read after the worker wrote its last one),
    and the system attribute ``gcrl_hpo.released_from`` = the released trial's number
    (Optuna's retry history is carried over, a release does not count as a retry). A trial that is no longer RUNNING
    (it completed, or another worker already failed it as stale and enqueued its copy) is left alone, so a
    configuration is never queued twice.
    """
    trial_ids = list(trial_ids)
    if not trial_ids:
        return []
    copies: list[int] = []
    # Under the landscape's lock, as in fail_stale: no manager sees a released configuration before its copy exists.
    with study_lock(storage, storage.get_study_name_from_id(study_id)):
        for trial_id in trial_ids:
            copy = _release_one(storage, study_id, trial_id, reason)
            if copy is not None:
                copies.append(copy)
    return copies


def _release_one(storage: BaseStorage, study_id: int, trial_id: int, reason: str) -> int | None:
    """Release one trial (see :func:`release_trials`); the WAITING copy's trial id, or ``None`` when it was no
    longer RUNNING."""
    trial = storage.get_trial(trial_id)
    if trial.state != TrialState.RUNNING:
        return None
    try:
        storage.set_trial_user_attr(trial_id, RELEASED_ATTR, {"reason": reason})
        if not storage.set_trial_state_values(trial_id, TrialState.FAIL):
            return None
    except UpdateFinishedTrialError:
        return None
    system_attrs = copyable_system_attrs(trial.system_attrs)
    system_attrs[RELEASED_FROM_ATTR] = trial.number
    template = optuna.trial.create_trial(
        state=TrialState.WAITING,
        params=trial.params,
        distributions=trial.distributions,
        user_attrs=config_user_attrs(trial.user_attrs),
        system_attrs=system_attrs,
    )
    return storage.create_new_trial(study_id, template_trial=template)
