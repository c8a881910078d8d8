"""Removing a landscape: its studies from the storage and its artifacts from the artifact store, nothing else.

:func:`plan_deletion` reads everything first and changes nothing: the landscape's studies (``<name>/phase-<i>``
and ``<name>/calibration``), their trials, and the artifacts they hold, i.e. every id under an ``artifact_id`` key of
their attributes, every Optuna artifact record on them, and the landscape's snapshots (named by it:
``schema.snapshot_artifact_id``). An artifact that a study of *another* landscape also references (a tuning study that
started from one of its checkpoints) is kept, and the plan says so. A landscape with a RUNNING trial is refused
unless ``force``: a live worker would fail mid-upload.

:func:`delete_landscape` then deletes the studies first, under the landscape's lock (so no manager opens a phase
meanwhile), and the artifacts after: a deletion interrupted in between leaves only unreferenced objects, which
``gcrl-hpo gc`` finds, and never a study whose artifacts are gone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from optuna.artifacts import get_all_artifact_meta
from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.storage.artifact_gc import Orphan, attribute_artifact_ids, list_stored_objects, remove_orphans
from gcrl_hpo.storage.locks import landscape_lock
from gcrl_hpo.storage.schema.names import parse_snapshot_artifact_id
from gcrl_hpo.storage.urls import StorageError

__all__ = ["DeletionPlan", "LandscapeBusyError", "delete_landscape", "landscape_studies", "plan_deletion"]


class LandscapeBusyError(StorageError):
    """The landscape has RUNNING trials: its workers are (or were, if they died) training it."""


def landscape_studies(storage: BaseStorage, landscape: str) -> list[str]:
    """The names of ``landscape``'s studies in ``storage``: its phase studies and its calibration study."""
    prefix = f"{landscape}/"
    names = [s.study_name for s in storage.get_all_studies() if s.study_name.startswith(prefix)]
    return sorted(n for n in names if n.count("/") == 1)


def _study_artifacts(storage: BaseStorage, name: str) -> tuple[set[str], int, int]:
    """The artifact ids a study references or records, its trial count and its RUNNING trials."""
    study_id = storage.get_study_id_from_name(name)
    ids: set[str] = set()
    attribute_artifact_ids(storage.get_study_user_attrs(study_id), ids)
    records = storage.get_study_system_attrs(study_id)
    ids |= {key.removeprefix("artifacts:") for key in records if key.startswith("artifacts:")}
    trials = storage.get_all_trials(study_id, deepcopy=False)
    for trial in trials:
        attribute_artifact_ids(trial.user_attrs, ids)
        ids |= {meta.artifact_id for meta in get_all_artifact_meta(trial, storage=storage)}
    return ids, len(trials), sum(trial.state == TrialState.RUNNING for trial in trials)


@dataclass
class DeletionPlan:
    """What :func:`delete_landscape` removes: ``studies`` (with ``trials`` trials in all, ``running`` of them
    RUNNING) and ``artifacts`` (id → size in the store); ``kept`` the ids another landscape's studies also reference,
    ``absent`` the ids referenced but no longer in the store."""

    landscape: str
    studies: list[str]
    trials: int
    running: int
    artifacts: dict[str, int]
    kept: list[str] = field(default_factory=list)
    absent: list[str] = field(default_factory=list)

    @property
    def bytes(self) -> int:
        return sum(self.artifacts.values())


def plan_deletion(storage: BaseStorage, landscape: str, artifact_uri: str | None = None) -> DeletionPlan:
    """Read what deleting ``landscape`` removes (see the module docstring); writes nothing. A landscape without
    studies is a :class:`StorageError` naming the landscapes the storage holds."""
    studies = landscape_studies(storage, landscape)
    if not studies:
        known = sorted({s.study_name.split("/")[0] for s in storage.get_all_studies() if "/" in s.study_name})
        raise StorageError(
            f"no landscape {landscape!r} in this storage (it holds: {', '.join(known) or 'none'}); nothing deleted"
        )
    ours: set[str] = set()
    trials = running = 0
    for name in studies:
        ids, count, busy = _study_artifacts(storage, name)
        ours |= ids
        trials += count
        running += busy
    others: set[str] = set()
    for frozen in storage.get_all_studies():
        if frozen.study_name not in studies:
            others |= _study_artifacts(storage, frozen.study_name)[0]
    stored = {item.artifact_id: item.size for item in list_stored_objects(artifact_uri)}
    for artifact_id in stored:
        parsed = parse_snapshot_artifact_id(artifact_id)
        if parsed is not None and parsed[0] == landscape:
            ours.add(artifact_id)
    kept = sorted(ours & others)
    remove = sorted(ours - others)
    return DeletionPlan(
        landscape=landscape,
        studies=studies,
        trials=trials,
        running=running,
        artifacts={a: stored[a] for a in remove if a in stored},
        kept=kept,
        absent=[a for a in remove if a not in stored],
    )


def delete_landscape(storage: BaseStorage, store: Any, plan: DeletionPlan, force: bool = False) -> int:
    """Carry out ``plan``: delete its studies (under the landscape's lock), then its artifacts; returns the bytes
    freed. Refused with :class:`LandscapeBusyError` when the plan found RUNNING trials, unless ``force``."""
    if plan.running and not force:
        raise LandscapeBusyError(
            f"landscape {plan.landscape!r} has {plan.running} RUNNING trial(s): workers are training it. Stop them "
            "first (a stopped worker releases its trials), or pass --force if they are dead; nothing deleted"
        )
    with landscape_lock(storage, plan.landscape):
        for name in plan.studies:
            storage.delete_study(storage.get_study_id_from_name(name))
    return remove_orphans(store, [Orphan("unreferenced", a, size, 0.0) for a, size in plan.artifacts.items()])
