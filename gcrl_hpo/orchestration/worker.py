"""The worker loop: claim waiting trials of a landscape's open phase, train them batched, store the results.

A worker needs only the storage URL, the artifact store and the landscape's name: the spec, the design, the phase
boundaries and the start checkpoints are all read from the storage. While it trains, a heartbeat thread keeps its
trials alive; a worker that dies stops beating and :func:`~gcrl_hpo.storage.heartbeats.fail_stale` (called by every
worker and the manager) returns its trials to the queue. Ctrl-C releases the claimed trials at once; nothing
half-written is ever COMPLETE, because a trial is completed only after its checkpoints are uploaded and its results
written.

**Snapshots.** Every ``[worker] snapshot_seconds`` of training (0: never) the worker uploads a training snapshot of
each trial it trains (:func:`~gcrl_hpo.training.snapshot.snapshot_bytes`: that trial's members' whole training state
at one
step), records it as the trial's ``snapshot`` attribute and removes the trial's previous one. Release and retry
copies carry ``snapshot`` over, so whoever claims the copy resumes from that step (``resumed_from`` records where)
with the result an uninterrupted run would have given. Claimed trials whose snapshots are at different steps (or
that have none) train as separate batches, one per step. A snapshot that fails its checks (checksum, or another
landscape, phase, configuration or agent) is refused with a warning and an event naming why, and the trial trains
from its phase start. A completed trial's snapshots are removed from the artifact store.

**Stopping.** ``WorkerContext.stop`` (default the process's :data:`~gcrl_hpo.orchestration.stopping.STOP`) is checked at
every training step boundary and between polls; SIGTERM / SIGHUP request it within
:func:`~gcrl_hpo.orchestration.stopping.stop_on_signals`. A stopped worker writes a last snapshot when there is time,
releases its claimed trials and raises :class:`~gcrl_hpo.orchestration.stopping.WorkerStopped` (its ``released`` lists
the trials given back).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import optuna
from optuna.exceptions import UpdateFinishedTrialError
from optuna.trial import TrialState

from gcrl_hpo.data.fingerprint import dataset_fingerprint
from gcrl_hpo.data.loading import OfflineData, load_offline_data
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.axes import STRUCTURAL_FIELDS, structure_key
from gcrl_hpo.landscape.design import DesignPoint, design_from_dicts
from gcrl_hpo.landscape.execution import Execution, check_device_available
from gcrl_hpo.landscape.numerics import check_numerics
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.orchestration.events import (
    EventCallback,
    TrainingProgress,
    TrialResumed,
    TrialsClaimed,
    TrialsCompleted,
    TrialsReleased,
)
from gcrl_hpo.orchestration.manager import check_fingerprint, landscape_complete, open_phase
from gcrl_hpo.orchestration.phase_job import build_agent, point_config, run_phase_job
from gcrl_hpo.orchestration.snapshots import SnapshotWriter, load_snapshot, start_record, trained_before
from gcrl_hpo.orchestration.stopping import STOP, StopRequest, WorkerStopped
from gcrl_hpo.storage.artifacts import download_bytes, upload_bytes
from gcrl_hpo.storage.heartbeats import HeartbeatThread, fail_stale
from gcrl_hpo.storage.outages import StorageBrokenError, StorageOutageError, cause_text
from gcrl_hpo.storage.raw_arrays import diagnostics_npz_bytes, json_diagnostics
from gcrl_hpo.storage.rdb import storage_fail_fast
from gcrl_hpo.storage.schema import (
    StudyAttr,
    TrialAttr,
    checkpoint_filename,
    curves_filename,
    diagnostics_filename,
    study_name,
    worker_id,
    write_trial_attrs,
)
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.trial_queue import claim_waiting_trials, release_trials
from gcrl_hpo.training.checkpoint import read_member_checkpoint
from gcrl_hpo.training.curves import curves_json_bytes, intermediate_values
from gcrl_hpo.training.snapshot import TrainingSnapshot

_logger = logging.getLogger(__name__)


@dataclass
class WorkerContext:
    """What a worker keeps between claims: the storage handles, this machine's execution settings
    (:class:`~gcrl_hpo.landscape.execution.Execution`: dataset folder, device, members per worker, compile; unset
    fields keep the stored spec's), its stop request (default the process's
    :data:`~gcrl_hpo.orchestration.stopping.STOP`) and per-landscape caches (data, environments)."""

    storage: Any
    store: Any
    execution: Execution = field(default_factory=Execution)
    stop: StopRequest = field(default_factory=lambda: STOP)
    _data: dict[str, OfflineData] = field(default_factory=dict)
    _evaluators: dict[str, RolloutEvaluator] = field(default_factory=dict)
    _checked_devices: set[str] = field(default_factory=set)

    def spec(self, stored: dict[str, Any]) -> LandscapeSpec:
        """The stored spec with this machine's execution settings applied (its device checked once); refused when this
        code trains it differently from the code that stored it (:func:`~gcrl_hpo.landscape.numerics.check_numerics`).
        """
        spec = self.execution.apply(spec_from_dict(stored))
        check_numerics(stored, spec)
        if spec.device not in self._checked_devices:
            check_device_available(spec.device)
            self._checked_devices.add(spec.device)
        return spec

    def data(self, spec: LandscapeSpec, fingerprint: dict[str, Any] | None = None) -> OfflineData:
        """The landscape's data from this machine's dataset folder, checked against the stored ``fingerprint``
        (:class:`~gcrl_hpo.orchestration.manager.DatasetMismatchError` when it differs; ``None``: an old landscape)."""
        key = f"{spec.dataset}:{spec.dataset_dir}"
        if key not in self._data:
            data = load_offline_data(spec.dataset, spec.dataset_dir)
            if fingerprint is not None:
                found = dataset_fingerprint(data.train_path, data.val_path)
                check_fingerprint(fingerprint, found, str(data.train_path.parent))
            self._data[key] = data
        return self._data[key]

    def evaluator(self, spec: LandscapeSpec) -> RolloutEvaluator:
        evaluation = spec.evaluation
        key = f"{spec.dataset}:{evaluation.max_episode_steps}:{evaluation.policy_dtype}:{spec.worker.env_workers}"
        if key not in self._evaluators:
            self._evaluators[key] = RolloutEvaluator(
                spec.dataset,
                num_workers=spec.worker.env_workers,
                max_episode_steps=evaluation.max_episode_steps,
                policy_dtype=evaluation.torch_policy_dtype,
            )
        return self._evaluators[key]

    def close(self) -> None:
        for evaluator in self._evaluators.values():
            evaluator.close()
        self._evaluators.clear()


def _start_checkpoints(ctx: WorkerContext, spec: LandscapeSpec, record: dict[str, Any] | None, cache: dict):
    """seed → the start checkpoint of ``record`` (downloaded and verified once per artifact), or ``None``."""
    if not record:
        return None
    checkpoints = {}
    for ref in record["checkpoints"]:
        key = (ref["artifact_id"], ref["sha256"])
        if key not in cache:
            data = download_bytes(ctx.store, ref["artifact_id"], ref["sha256"])
            cache[key] = read_member_checkpoint(data, source=f"artifact {ref['artifact_id']}", agent=spec.agent)
        checkpoints[int(ref["seed"])] = cache[key]
    return checkpoints


def trial_point(spec: LandscapeSpec, trial: Any, design: dict[int, DesignPoint]) -> DesignPoint:
    """The configuration a trial trains: its design point, or (a tuning study has no design) its params."""
    index = int(trial.user_attrs[TrialAttr.CONFIG_INDEX])
    point = design.get(index)
    if point is not None:
        return point
    values = {name: trial.params[name] for name in spec.search_space.names}
    return DesignPoint(index=index, unit=(), values=values)


def work_once(ctx: WorkerContext, landscape: str, on_event: EventCallback | None = None) -> int:
    """Claim up to one batch of waiting trials of ``landscape``'s open phase, train and complete them.

    Returns the number of trials completed (0 when nothing was waiting). Whatever stops it (a stop request, Ctrl-C,
    an error) releases the trials it still holds first (:func:`~gcrl_hpo.storage.trial_queue.release_trials`).
    """
    ctx.stop.check()
    found = open_phase(ctx.storage, landscape)
    if found is None:
        return 0
    study = optuna.load_study(study_name=study_name(landscape, found), storage=ctx.storage)
    with ctx.stop.deferred():  # failing a stale trial and enqueuing its retry copy are not cut apart by a signal
        fail_stale(ctx.storage, study)
    ctx.stop.check()
    attrs = study.user_attrs
    spec = ctx.spec(attrs[StudyAttr.SPEC])
    ctx.storage.outage_seconds = spec.worker.storage_outage_seconds
    # Load (and fingerprint-check) the data before claiming: a machine with the wrong data trains nothing.
    ctx.data(spec, attrs.get(StudyAttr.DATASET_FINGERPRINT))
    study_id = ctx.storage.get_study_id_from_name(study.study_name)
    # A signal while claiming only records the stop (the claim finishes, then the trials are released below): no
    # trial is ever claimed without being released or trained.
    with ctx.stop.deferred():
        claimed = claim_waiting_trials(ctx.storage, study_id, spec.trials_per_claim, group=_structure_of(spec, attrs))
        if not claimed:
            return 0
        heartbeat = HeartbeatThread(ctx.storage, claimed)
        heartbeat.start()
    return train_held(ctx, study, spec, found, claimed, heartbeat, on_event)


def train_held(
    ctx: WorkerContext,
    study: optuna.Study,
    spec: LandscapeSpec,
    phase: int,
    held: list[int],
    heartbeat: HeartbeatThread,
    on_event: EventCallback | None = None,
) -> int:
    """Train and complete trials this process holds RUNNING (claimed WAITING trials, or trials a tuner asked for),
    whose ``heartbeat`` thread was started (within ``ctx.stop.deferred()``) as soon as they became RUNNING.

    Whatever stops the training (a stop request, Ctrl-C, an error) releases the trials still held first
    (:func:`~gcrl_hpo.storage.trial_queue.release_trials`). Returns the number of trials completed.
    """
    try:
        ctx.stop.check()
        return _train_claimed(ctx, study, spec, study.user_attrs, phase, held, on_event)
    except BaseException as err:
        with ctx.stop.deferred():  # a signal now must not cut the release short
            reason = f"worker stopped ({err.reason})" if isinstance(err, WorkerStopped) else None
            # A storage that already failed is tried once, not waited for: the trials then go stale and return to
            # the queue after the grace period.
            lost = isinstance(err, (StorageBrokenError, StorageOutageError))
            try:
                with storage_fail_fast() if lost else contextlib.nullcontext():
                    study_id = ctx.storage.get_study_id_from_name(study.study_name)
                    released = _release(ctx, study_id, held, reason or "worker stopped or failed")
            except Exception as release_error:  # noqa: BLE001 - the error that stopped training is the one to raise
                _logger.warning(
                    "could not release trials %s (%s): they return to the queue after the grace period",
                    held, cause_text(release_error),
                )  # fmt: skip
                released = []
            if isinstance(err, WorkerStopped):
                err.released.extend(released)
            if on_event and released:
                on_event(TrialsReleased(phase, released, reason or "worker stopped or failed"))
        raise
    finally:
        heartbeat.stop()


def _structure_of(spec: LandscapeSpec, attrs: dict[str, Any]) -> Callable[[Any], Any] | None:
    """The claim's grouping (a WAITING trial → its configuration's network structure), or ``None`` when every
    configuration of the landscape shares one (no structural axis: any trials can train together)."""
    if not any(name in STRUCTURAL_FIELDS for name in spec.search_space.names):
        return None
    design = {point.index: point for point in design_from_dicts(attrs[StudyAttr.DESIGN])}

    def structure(trial: Any) -> Any:
        point = design.get(int(trial.user_attrs.get(TrialAttr.CONFIG_INDEX, -1)))
        return None if point is None else structure_key(point_config(spec, point))

    return structure


def _release(ctx: WorkerContext, study_id: int, claimed: list[int], reason: str) -> list[int]:
    """Release the claimed trials still RUNNING; return the numbers of those given back."""
    release_trials(ctx.storage, study_id, claimed, reason=reason)
    released = []
    for trial_id in claimed:
        try:
            trial = ctx.storage.get_trial(trial_id)
        except Exception:  # noqa: BLE001 - only for the report; the release itself is done
            continue
        if trial.state == TrialState.FAIL and TrialAttr.RELEASED in trial.user_attrs:
            released.append(trial.number)
    return released


def _train_claimed(ctx, study, spec, attrs, phase, claimed, on_event) -> int:
    design = {point.index: point for point in design_from_dicts(attrs.get(StudyAttr.DESIGN) or [])}
    trials = [ctx.storage.get_trial(trial_id) for trial_id in claimed]
    data = ctx.data(spec, attrs.get(StudyAttr.DATASET_FINGERPRINT))
    start_step = int(attrs[StudyAttr.START_STEP])
    points = {t.number: trial_point(spec, t, design) for t in trials}
    cache: dict = {}
    starts = {t.number: _start_checkpoints(ctx, spec, start_record(attrs, t), cache) for t in trials}
    if on_event:
        on_event(TrialsClaimed(phase, [t.number for t in trials]))
    # Trials resume from their snapshots; one training batch per (step to resume from, network structure).
    snapshots: dict[int, TrainingSnapshot] = {}
    groups: dict[tuple[int, Any], list[Any]] = {}
    for trial in trials:
        point = points[trial.number]
        structure = structure_key(point_config(spec, point))
        agent = build_agent(spec, data, [point])
        snapshot = load_snapshot(ctx, spec, attrs, phase, trial, point, agent, on_event)
        if snapshot is not None:
            snapshots[trial.number] = snapshot
            record = trial.user_attrs[TrialAttr.SNAPSHOT]
            resumed_from = {
                "trial_number": int(record["trial_number"]),
                "step": snapshot.step,
                "artifact_id": record["artifact_id"],
            }
            write_trial_attrs(ctx.storage, storage_trial_id(trial), resumed_from=resumed_from)
            if on_event:
                on_event(TrialResumed(phase, trial.number, **resumed_from))
        groups.setdefault((snapshot.step if snapshot is not None else start_step, structure), []).append(trial)
    me = worker_id()
    completed = 0
    for key in sorted(groups, key=lambda k: -k[0]):  # the furthest along first
        group, resume_step = groups[key], key[0]
        completed += _train_group(
            ctx, spec, attrs, phase, group, points, data, starts, snapshots, on_event, me, resume_step
        )
    if on_event:
        on_event(TrialsCompleted(phase, [t.number for t in trials]))
    return completed


def _train_group(ctx, spec, attrs, phase, trials, points, data, starts, snapshots, on_event, me, step):
    """Train, evaluate and store one batch of claimed trials that all continue from phase step ``step``."""
    points = [points[trial.number] for trial in trials]
    start_checkpoints = [starts[trial.number] for trial in trials]
    if all(start is None for start in start_checkpoints):
        start_checkpoints = None
    start_step, end_step = int(attrs[StudyAttr.START_STEP]), int(attrs[StudyAttr.END_STEP])
    resume = [snapshots[t.number] for t in trials] if step != start_step else None
    resumed = {t.number: t.user_attrs[TrialAttr.SNAPSHOT] for t in trials if t.number in snapshots}
    writer = SnapshotWriter(ctx, spec, attrs, phase, trials, points, resumed, on_event)

    def progress(done: int, total: int) -> None:
        if on_event:
            on_event(TrainingProgress(phase, done, total, len(points) * spec.seeds))

    result = run_phase_job(
        spec,
        data,
        phase,
        points,
        start_step=start_step,
        end_step=end_step,
        start_checkpoints=start_checkpoints,
        evaluator=ctx.evaluator(spec),
        on_progress=progress,
        compile=spec.worker.compile,
        resume=resume,
        on_snapshot=writer,
        snapshot_seconds=spec.worker.snapshot_seconds,
        stop=ctx.stop,
    )
    completed = 0
    for trial, config in zip(trials, result.configs, strict=True):
        if ctx.storage.get_trial(storage_trial_id(trial)).state != TrialState.RUNNING:
            continue  # failed as stale meanwhile (e.g. a long pause): its retry copy becomes the result
        try:
            before = trained_before(resumed.get(trial.number))
            done = _store_result(ctx, spec, phase, trial, config, result, me, before)
        except UpdateFinishedTrialError:
            continue
        completed += done
        writer.discard(trial)
    return completed


def _store_result(ctx, spec, phase, trial, config, result, me, seconds_before: float = 0.0) -> int:
    """Upload one configuration's checkpoints, diagnostic arrays and learning curves (also reported as its
    intermediate values), write its results, complete its trial.

    ``seconds_before``: the seconds the trial had trained before this run resumed it (its snapshot's), added to
    this run's ``train_seconds``."""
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
    if config.curves:
        identity = {"landscape": spec.name, "phase": phase, "config_index": config.config_index}
        blob = curves_json_bytes(config.seeds, config.curves, **identity)
        filename = curves_filename(spec.name, phase, config.config_index)
        artifact_id, digest = upload_bytes(trial, ctx.store, blob, filename, ctx.storage)
        diagnostics[TrialAttr.CURVES_ARTIFACT] = {"artifact_id": artifact_id, "sha256": digest}
        for step, value in intermediate_values(config.curves):
            ctx.storage.set_trial_intermediate_value(storage_trial_id(trial), step, value)
    seeds = len(config.seeds)
    write_trial_attrs(
        ctx.storage,
        storage_trial_id(trial),
        seeds=config.seeds,
        success=config.success,
        r_dist=config.r_dist,
        diverged=config.diverged,
        diverged_at=config.diverged_at,
        steps=config.steps,
        # Members of one batch train and evaluate together: each seed records the batch's wall time.
        train_seconds=[seconds_before + result.train_seconds] * seeds,
        eval_seconds=[result.eval_seconds] * seeds,
        diagnostics_seconds=[result.diagnostics_seconds] * seeds,
        batch_members=sum(len(c.seeds) for c in result.configs),
        checkpoints=records,
        worker=me,
        **diagnostics,
    )
    ctx.storage.set_trial_state_values(storage_trial_id(trial), TrialState.COMPLETE, values=[config.mean_success])
    return 1


def run_worker(
    ctx: WorkerContext,
    landscape: str,
    poll_seconds: float = 2.0,
    on_event: EventCallback | None = None,
    is_finished: Callable[[], bool] | None = None,
) -> int:
    """Work until the landscape is complete (or ``is_finished()``); return the number of trials completed.

    A stop request (``ctx.stop``: a signal within :func:`~gcrl_hpo.orchestration.stopping.stop_on_signals`, or a
    programmatic ``request``) ends it with :class:`~gcrl_hpo.orchestration.stopping.WorkerStopped` after the claimed
    trials were released (``released`` lists them; ``completed`` is the number completed before)."""
    done = 0
    try:
        while True:
            completed = work_once(ctx, landscape, on_event)
            done += completed
            if completed:
                continue
            if landscape_complete(ctx.storage, landscape) or (is_finished is not None and is_finished()):
                return done
            if ctx.stop.wait(poll_seconds):
                raise ctx.stop.error()
    except WorkerStopped as stopped:
        stopped.completed = done
        raise
