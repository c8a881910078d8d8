"""The worker loop: claim waiting trials of a landscape's open phase, train them batched, store the results.

A worker needs only the storage URL, the artifact store and the landscape's name: the spec, the design, the phase
boundaries and the start checkpoints are all read from the storage. While it trains, a heartbeat thread keeps its
trials alive; a worker that dies stops beating and :func:`~gcrl_hpo.storage.rdb.fail_stale` (called by every worker
and the manager) returns its trials to the queue. Ctrl-C releases the claimed trials at once; nothing half-written is
ever COMPLETE, because a trial is completed only after its checkpoints are uploaded and its results written.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import optuna
from optuna.exceptions import UpdateFinishedTrialError
from optuna.trial import TrialState

from gcrl_hpo.checkpoint import read_member_checkpoint
from gcrl_hpo.data.fingerprint import dataset_fingerprint
from gcrl_hpo.data.loading import OfflineData, load_offline_data
from gcrl_hpo.diagnostics import diagnostics_npz_bytes, json_diagnostics
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.design import design_from_dicts
from gcrl_hpo.landscape.execution import Execution, check_device_available
from gcrl_hpo.landscape.manager import check_fingerprint, landscape_complete, open_phase
from gcrl_hpo.landscape.phase_job import run_phase_job
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.storage.artifacts import download_bytes, upload_bytes
from gcrl_hpo.storage.rdb import HeartbeatThread, claim_waiting_trials, fail_stale, release_trials
from gcrl_hpo.storage.schema import (
    StudyAttr,
    TrialAttr,
    checkpoint_filename,
    diagnostics_filename,
    study_name,
    worker_id,
    write_trial_attrs,
)

WorkerEvent = Callable[[dict[str, Any]], None]


@dataclass
class WorkerContext:
    """What a worker keeps between claims: the storage handles, this machine's execution settings
    (:class:`~gcrl_hpo.landscape.execution.Execution`: dataset folder, device, members per worker, compile; unset
    fields keep the stored spec's) and per-landscape caches (data, environments)."""

    storage: Any
    store: Any
    execution: Execution = field(default_factory=Execution)
    _data: dict[str, OfflineData] = field(default_factory=dict)
    _evaluators: dict[str, RolloutEvaluator] = field(default_factory=dict)
    _checked_devices: set[str] = field(default_factory=set)

    def spec(self, stored: dict[str, Any]) -> LandscapeSpec:
        """The stored spec with this machine's execution settings applied (its device checked once)."""
        spec = self.execution.apply(spec_from_dict(stored))
        if spec.device not in self._checked_devices:
            check_device_available(spec.device)
            self._checked_devices.add(spec.device)
        return spec

    def data(self, spec: LandscapeSpec, fingerprint: dict[str, Any] | None = None) -> OfflineData:
        """The landscape's data from this machine's dataset folder, checked against the stored ``fingerprint``
        (:class:`~gcrl_hpo.landscape.manager.DatasetMismatchError` when it differs; ``None``: an old landscape)."""
        key = f"{spec.dataset}:{spec.dataset_dir}"
        if key not in self._data:
            data = load_offline_data(spec.dataset, spec.dataset_dir)
            if fingerprint is not None:
                found = dataset_fingerprint(data.train_path, data.val_path)
                check_fingerprint(fingerprint, found, str(data.train_path.parent))
            self._data[key] = data
        return self._data[key]

    def evaluator(self, spec: LandscapeSpec) -> RolloutEvaluator:
        key = f"{spec.dataset}:{spec.evaluation.max_episode_steps}:{spec.evaluation.policy_dtype}"
        if key not in self._evaluators:
            self._evaluators[key] = RolloutEvaluator(
                spec.dataset,
                max_episode_steps=spec.evaluation.max_episode_steps,
                policy_dtype=spec.evaluation.torch_policy_dtype,
            )
        return self._evaluators[key]

    def close(self) -> None:
        for evaluator in self._evaluators.values():
            evaluator.close()
        self._evaluators.clear()


def _start_checkpoints(ctx: WorkerContext, spec: LandscapeSpec, attrs: dict[str, Any]):
    lineage = attrs.get(StudyAttr.LINEAGE)
    if not lineage:
        return None
    agent_name = spec.agent
    checkpoints = {}
    for record in lineage["checkpoints"]:
        data = download_bytes(ctx.store, record["artifact_id"], record["sha256"])
        checkpoints[int(record["seed"])] = read_member_checkpoint(
            data, source=f"artifact {record['artifact_id']}", agent=agent_name
        )
    return checkpoints


def work_once(ctx: WorkerContext, landscape: str, on_event: WorkerEvent | None = None) -> int:
    """Claim up to one batch of waiting trials of ``landscape``'s open phase, train and complete them.

    Returns the number of trials completed (0 when nothing was waiting).
    """
    found = open_phase(ctx.storage, landscape)
    if found is None:
        return 0
    study = optuna.load_study(study_name=study_name(landscape, found), storage=ctx.storage)
    fail_stale(study)
    attrs = study.user_attrs
    spec = ctx.spec(attrs[StudyAttr.SPEC])
    # Load (and fingerprint-check) the data before claiming: a machine with the wrong data trains nothing.
    ctx.data(spec, attrs.get(StudyAttr.DATASET_FINGERPRINT))
    study_id = study._study_id
    claimed = claim_waiting_trials(ctx.storage, study_id, spec.trials_per_claim)
    if not claimed:
        return 0
    with HeartbeatThread(ctx.storage, claimed):
        try:
            return _train_claimed(ctx, study, spec, attrs, found, claimed, on_event)
        except BaseException:
            release_trials(ctx.storage, study_id, claimed, reason="worker stopped or failed")
            raise


def _train_claimed(ctx, study, spec, attrs, phase, claimed, on_event) -> int:
    design = {point.index: point for point in design_from_dicts(attrs[StudyAttr.DESIGN])}
    trials = [ctx.storage.get_trial(trial_id) for trial_id in claimed]
    points = [design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])] for trial in trials]
    data = ctx.data(spec, attrs.get(StudyAttr.DATASET_FINGERPRINT))
    start_checkpoints = _start_checkpoints(ctx, spec, attrs)
    if on_event:
        on_event({"event": "claimed", "phase": phase, "trials": [t.number for t in trials]})

    def progress(done: int, total: int) -> None:
        if on_event:
            on_event(
                {"event": "train", "phase": phase, "done": done, "total": total, "members": len(points) * spec.seeds}
            )

    result = run_phase_job(
        spec,
        data,
        phase,
        points,
        start_step=int(attrs[StudyAttr.START_STEP]),
        end_step=int(attrs[StudyAttr.END_STEP]),
        start_checkpoints=start_checkpoints,
        evaluator=ctx.evaluator(spec),
        on_progress=progress,
        compile=spec.worker.compile,
    )
    me = worker_id()
    completed = 0
    for trial, config in zip(trials, result.configs, strict=True):
        if ctx.storage.get_trial(trial._trial_id).state != TrialState.RUNNING:
            continue  # failed as stale meanwhile (e.g. a long pause): its retry copy becomes the result
        try:
            completed += _store_result(ctx, spec, phase, trial, config, result, me)
        except UpdateFinishedTrialError:
            continue
    if on_event:
        on_event({"event": "completed", "phase": phase, "trials": [t.number for t in trials]})
    return completed


def _store_result(ctx, spec, phase, trial, config, result, me) -> int:
    """Upload one configuration's checkpoints and diagnostic arrays, write its results, complete its trial."""
    records = []
    for seed, blob in zip(config.seeds, config.checkpoints, strict=True):
        filename = checkpoint_filename(spec.name, phase, config.config_index, seed)
        artifact_id, digest = upload_bytes(trial, ctx.store, blob, filename, ctx.storage)
        records.append({"seed": seed, "artifact_id": artifact_id, "sha256": digest})
    # --- extraction diagnostics: the per-seed scalars as a trial attribute, the raw arrays as one .npz artifact.
    diagnostics: dict[str, Any] = {}
    if config.diagnostics:
        diagnostics[TrialAttr.DIAGNOSTICS] = json_diagnostics(config.diagnostics)
    if config.diagnostic_arrays:
        blob = diagnostics_npz_bytes(config.diagnostic_arrays)
        filename = diagnostics_filename(spec.name, phase, config.config_index)
        artifact_id, digest = upload_bytes(trial, ctx.store, blob, filename, ctx.storage)
        diagnostics[TrialAttr.DIAGNOSTICS_ARTIFACT] = {"artifact_id": artifact_id, "sha256": digest}
    # --- end of extraction diagnostics
    seeds = len(config.seeds)
    write_trial_attrs(
        ctx.storage,
        trial._trial_id,
        seeds=config.seeds,
        success=config.success,
        r_dist=config.r_dist,
        diverged=config.diverged,
        diverged_at=config.diverged_at,
        steps=config.steps,
        # Members of one batch train and evaluate together: each seed records the batch's wall time.
        train_seconds=[result.train_seconds] * seeds,
        eval_seconds=[result.eval_seconds] * seeds,
        checkpoints=records,
        worker=me,
        **diagnostics,
    )
    ctx.storage.set_trial_state_values(trial._trial_id, TrialState.COMPLETE, values=[config.mean_success])
    return 1


def run_worker(
    ctx: WorkerContext,
    landscape: str,
    poll_seconds: float = 2.0,
    on_event: WorkerEvent | None = None,
    is_finished: Callable[[], bool] | None = None,
) -> int:
    """Work until the landscape is complete (or ``is_finished()``); return the number of trials completed."""
    done = 0
    while True:
        completed = work_once(ctx, landscape, on_event)
        done += completed
        if completed:
            continue
        if landscape_complete(ctx.storage, landscape) or (is_finished is not None and is_finished()):
            return done
        time.sleep(poll_seconds)
