"""A trial's snapshots: what identifies them, verifying one to resume from, and writing them while training.

A worker uploads a snapshot of every trial it trains every ``[worker] snapshot_seconds``
(:func:`~gcrl_hpo.training.snapshot.snapshot_bytes`) and records it in the trial's ``snapshot`` attribute, so a
preempted or released trial resumes from there. Writing one never waits through a storage outage: the snapshot is
kept in :data:`PENDING_DIR` and training goes on; the next snapshot that reaches the storage replaces it. A storage
that is broken (a deleted or damaged SQLite file) stops training at that step boundary, the snapshot kept on disk.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from optuna.exceptions import UpdateFinishedTrialError

from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.events import SnapshotRefused, SnapshotWritten
from gcrl_hpo.orchestration.phase_job import config_rows, phase_members
from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes, put_bytes
from gcrl_hpo.storage.files import write_atomic
from gcrl_hpo.storage.outages import StorageBrokenError, StorageOutageError, cause_text, is_broken_storage, is_outage
from gcrl_hpo.storage.rdb import storage_fail_fast
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr, snapshot_artifact_id, write_trial_attrs
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.urls import mask_password
from gcrl_hpo.training.checkpoint import CheckpointError
from gcrl_hpo.training.snapshot import TrainingSnapshot, read_snapshot, snapshot_bytes

__all__ = [
    "PENDING_DIR",
    "SnapshotWriter",
    "load_snapshot",
    "remove_artifact",
    "snapshot_identity",
    "start_record",
    "trained_before",
]

_logger = logging.getLogger("gcrl_hpo.orchestration.worker")

PENDING_DIR = Path("gcrl-hpo-data") / "pending-snapshots"
"""Where (below the working folder) a worker keeps the snapshots the storage could not take."""


def start_record(attrs: dict[str, Any], trial: Any) -> dict[str, Any] | None:
    """Where a trial starts: its own ``start_from`` (a tuning study's promoted configuration continues its own
    checkpoints), else the phase's lineage (every configuration continues the previous phase's best), else nothing."""
    return trial.user_attrs.get(TrialAttr.START_FROM) or attrs.get(StudyAttr.LINEAGE) or None


def snapshot_identity(spec: LandscapeSpec, attrs: dict[str, Any], phase: int, trial: Any) -> dict[str, Any]:
    """What a trial's snapshot must match to continue it (stored in the snapshot's ``extra``)."""
    lineage = start_record(attrs, trial)
    config_index = int(trial.user_attrs[TrialAttr.CONFIG_INDEX])
    return {
        "landscape": spec.name,
        "phase": phase,
        "config_index": config_index,
        "seeds": list(range(spec.seeds)),
        "start_step": int(attrs[StudyAttr.START_STEP]),
        "end_step": int(attrs[StudyAttr.END_STEP]),
        "lineage_trial": None if not lineage else int(lineage["trial_number"]),
    }


def load_snapshot(ctx, spec, attrs, phase, trial, point, agent, on_event) -> TrainingSnapshot | None:
    """The verified snapshot a claimed trial resumes from, or ``None`` (none, or refused: trained from the start)."""
    record = trial.user_attrs.get(TrialAttr.SNAPSHOT)
    if not record:
        return None
    source = f"snapshot {record.get('artifact_id')} of trial {trial.number}"
    try:
        data = download_bytes(ctx.store, str(record["artifact_id"]), str(record["sha256"]))
        snapshot = read_snapshot(
            data,
            source=source,
            expected=snapshot_identity(spec, attrs, phase, trial),
            members=phase_members(spec, phase, [point]),
            agent=agent,
        )
        if snapshot.step != int(record["step"]):
            raise CheckpointError(f"{source} holds step {snapshot.step}, but its record says {record['step']}")
    except (ArtifactError, CheckpointError, KeyError, TypeError, ValueError) as err:
        _logger.warning("refused %s; it trains from the phase start: %s", source, err)
        if on_event:
            on_event(SnapshotRefused(phase, trial.number, str(err)))
        return None
    return snapshot


class SnapshotWriter:
    """Uploads one snapshot per trial of a training batch, records it, and removes the trial's previous one."""

    def __init__(self, ctx, spec, attrs, phase, trials, points, resumed, on_event) -> None:
        self.ctx, self.spec, self.attrs, self.phase = ctx, spec, attrs, phase
        self.trials, self.points, self.on_event = trials, points, on_event
        # The snapshot each trial holds now (the one it resumed from, if any), and every snapshot artifact it owns.
        self.records = {t.number: resumed.get(t.number) for t in trials}
        self.owned = {t.number: [r["artifact_id"]] if (r := resumed.get(t.number)) else [] for t in trials}
        self.lost: set[int] = set()  # trials that finished elsewhere (failed as stale meanwhile)
        self.pending: dict[int, Path] = {}  # snapshots kept on local disk while the storage was unreachable
        # Training seconds before this run (the resumed snapshot's), and when this run started: a snapshot records
        # the trial's training time so far, so a trial resumed any number of times reports all of it.
        self.started = time.perf_counter()
        self.prior_seconds = {n: trained_before(r) for n, r in self.records.items()}

    def __call__(self, trainer, step: int) -> None:
        start = time.perf_counter()
        size = 0
        written = []
        for position, (trial, point) in enumerate(zip(self.trials, self.points, strict=True)):
            if trial.number in self.lost:
                continue
            extra = {**snapshot_identity(self.spec, self.attrs, self.phase, trial), "trial": trial.number}
            blob = snapshot_bytes(trainer, config_rows(position, self.spec.seeds), step, extra=extra)
            artifact_id = snapshot_artifact_id(self.spec.name, self.phase, point.index, step)
            record = self._write(trial, blob, artifact_id, step)
            if record is None:
                continue
            previous = self.records[trial.number]
            self.records[trial.number] = record
            self.owned[trial.number].append(record["artifact_id"])
            if previous is not None:
                remove_artifact(self.ctx.store, previous["artifact_id"])
                self.owned[trial.number].remove(previous["artifact_id"])
            size += len(blob)
            written.append(trial.number)
        if self.on_event and written:
            self.on_event(SnapshotWritten(self.phase, int(step), written, size, time.perf_counter() - start))

    def _write(self, trial, blob: bytes, artifact_id: str, step: int) -> dict[str, Any] | None:
        """Write one snapshot under ``artifact_id`` (no Optuna artifact record: it is removed once superseded) and
        record it, trying the storage once (no waiting through an outage: training goes on).

        Returns the record, or ``None`` when it was not written: the trial finished elsewhere, the artifact store
        failed (logged), or the storage is unreachable (the snapshot is kept in :data:`PENDING_DIR` until a later one
        reaches the storage). A storage that is broken, not just unreachable (its SQLite file deleted or corrupt),
        stops training here with :class:`StorageBrokenError`, the snapshot kept on local disk.
        """
        written = False
        try:
            with storage_fail_fast():
                digest = put_bytes(self.ctx.store, artifact_id, blob)
                written = True
                record = {
                    "artifact_id": artifact_id,
                    "sha256": digest,
                    "step": int(step),
                    "trial_number": trial.number,
                    "bytes": len(blob),
                    "train_seconds": self.prior_seconds[trial.number] + time.perf_counter() - self.started,
                }
                write_trial_attrs(self.ctx.storage, storage_trial_id(trial), snapshot=record)
        except UpdateFinishedTrialError:
            self.lost.add(trial.number)
            if written:
                remove_artifact(self.ctx.store, artifact_id)
            return None
        except Exception as err:  # noqa: BLE001 - a snapshot saves time; failing one must not stop training
            if written:
                remove_artifact(self.ctx.store, artifact_id)
            if is_outage(err) or isinstance(err, StorageOutageError):
                kept = self._keep(trial, blob, artifact_id)
                _logger.warning(
                    "snapshot of trial %d at step %d kept at %s until the storage is back: %s",
                    trial.number, step, kept, cause_text(err),
                )  # fmt: skip
                return None
            if is_broken_storage(err):
                kept = self._keep(trial, blob, artifact_id)
                raise StorageBrokenError(
                    f"the storage {mask_password(self.ctx.storage.url)} failed while trial {trial.number} trained: "
                    f"{cause_text(err)}. Its snapshot at step {step} is kept at {kept}. Fix: restore the storage (a "
                    "deleted or damaged SQLite file is not re-created), then run the worker again"
                ) from None
            _logger.warning("snapshot of trial %d at step %d failed: %s", trial.number, step, err)
            return None
        self._forget(trial)
        return record

    def _keep(self, trial, blob: bytes, artifact_id: str) -> Path:
        """Write ``blob`` to the local pending folder (replacing this trial's earlier pending snapshot)."""
        self._forget(trial)
        path = PENDING_DIR / f"{artifact_id}.safetensors"
        write_atomic(path, lambda handle: handle.write(blob))
        self.pending[trial.number] = path
        return path

    def _forget(self, trial) -> None:
        path = self.pending.pop(trial.number, None)
        if path is not None:
            path.unlink(missing_ok=True)

    def discard(self, trial) -> None:
        """Remove every snapshot artifact of ``trial`` and its local pending snapshot (it is complete)."""
        for artifact_id in self.owned.get(trial.number, []):
            remove_artifact(self.ctx.store, artifact_id)
        self.owned[trial.number] = []
        self._forget(trial)


def trained_before(record: dict[str, Any] | None) -> float:
    """The training seconds a snapshot record says its trial had trained when it was taken (0 without a record, or
    for a record written before snapshots kept them)."""
    return float((record or {}).get("train_seconds") or 0.0)


def remove_artifact(store: Any, artifact_id: str) -> None:
    try:
        store.remove(artifact_id)
    except Exception as err:  # noqa: BLE001 - already gone, or the store is unreachable: only space is lost
        _logger.debug("could not remove artifact %s: %s", artifact_id, err)
