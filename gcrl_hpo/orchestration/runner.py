"""``gcrl-hpo run``: create or resume a landscape and drive it to the end with N local workers.

With one worker, this process alternates between working (claim, train, complete) and managing (complete phases,
chain the next). With N > 1 it starts N worker processes and only manages: it returns stale trials to the queue,
completes phases and enqueues the next, and reports progress. Remote workers (``gcrl-hpo worker``) can join either
way through the same storage. Everything lives in the storage, so interrupting and re-running resumes.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time
from typing import Any

import optuna

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.execution import Execution, check_device_available
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.events import CalibrationProgress, Event, EventCallback, PhaseStatus, StatusChanged
from gcrl_hpo.orchestration.manager import (
    PhaseCompleted,
    advance,
    check_fingerprint,
    check_same_landscape,
    phase_counts,
    phase_size,
    stored_fingerprint,
    stored_spec_dict,
)
from gcrl_hpo.orchestration.stopping import STOP, StopRequest, WorkerStopped, exit_at_once, stop_on_signals
from gcrl_hpo.orchestration.worker import WorkerContext, run_worker, work_once
from gcrl_hpo.storage.artifacts import check_artifact_uri, open_artifact_store
from gcrl_hpo.storage.heartbeats import fail_stale
from gcrl_hpo.storage.rdb import StorageMissingError, open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.storage.urls import resolve_storage_url


def phase_status(storage: Any, spec: LandscapeSpec, phase: int, started: float) -> PhaseStatus:
    study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
    counts = phase_counts(study)

    done = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    start_step = int(study.user_attrs.get(StudyAttr.START_STEP, 0))
    member_steps = sum(sum(s - start_step for s in t.user_attrs.get(TrialAttr.STEPS, [])) for t in done)
    elapsed = max(time.time() - started, 1e-9)
    rate = member_steps / elapsed if member_steps else None
    size = phase_size(spec, phase)
    remaining = size - counts["configs_done"]
    eta = None
    if counts["configs_done"] and remaining:
        eta = elapsed / counts["configs_done"] * remaining
    return PhaseStatus(
        phase=phase,
        complete=counts["complete"],
        running=counts["running"],
        waiting=counts["waiting"],
        failed=counts["failed"],
        configs_done=counts["configs_done"],
        design_size=size,
        member_steps_per_s=rate,
        eta_seconds=eta,
    )


def _die_with_parent() -> None:
    """Ask Linux to send this process SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``); a no-op elsewhere.

    A ``gcrl-hpo run --workers N`` killed with SIGKILL then takes its worker processes with it (each releases its
    trials on SIGTERM); :func:`run_worker` also stops when it sees its parent gone, for systems without prctl."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def _worker_process(
    landscape: str,
    storage_url: str,
    artifact_uri: str,
    execution: Execution,
    heartbeat: dict,
    threads: int,
    parent: int,
) -> None:
    _die_with_parent()
    if os.getppid() != parent:  # the parent died before prctl took effect
        return
    import torch

    # N workers share the machine's cores: oversubscribed OpenMP threads spin and stall each other.
    torch.set_num_threads(threads)
    storage = open_storage(storage_url, create=False, **heartbeat)
    ctx = WorkerContext(storage, open_artifact_store(artifact_uri), execution=execution)
    # SIGTERM (the parent stopping us, or dying: PR_SET_PDEATHSIG) and SIGHUP snapshot and release the claimed trials.
    stopped = False
    try:
        with stop_on_signals(stop=ctx.stop):
            run_worker(ctx, landscape, is_finished=lambda: os.getppid() != parent)
    except (KeyboardInterrupt, WorkerStopped):
        stopped = True
    finally:
        ctx.close()
    if stopped:  # everything is released and written: gone at once, without the interpreter's teardown
        exit_at_once(0)


def prepare_landscape(
    spec: LandscapeSpec,
    storage_url: str | None,
    execution: Execution | None = None,
    grace_period: int | None = None,
    heartbeat_interval: int | None = None,
    create: bool = True,
) -> tuple[Any, LandscapeSpec, dict[str, Any]]:
    """Validate everything ``run`` needs before anything is written: this machine's execution settings, its device,
    the dataset files (present, valid, fingerprinted) and, when the storage already holds the landscape, that its
    identity and data fingerprint match. Returns ``(storage, spec with this machine's execution, fingerprint)``.

    Nothing is written to the storage: an existing one is opened read-only first, and a new one (SQLite file,
    Optuna's tables) is created only after every other check passed, and only with ``create`` (otherwise the storage
    returned is ``None`` when there is none yet, e.g. for a dry run).
    """
    from gcrl_hpo.data.fingerprint import dataset_fingerprint
    from gcrl_hpo.data.loading import load_offline_data

    local = (execution or Execution()).over(Execution.of(spec)).apply(spec)
    check_device_available(local.device)
    data = load_offline_data(local.dataset, local.dataset_dir)
    fingerprint = dataset_fingerprint(data.train_path, data.val_path)
    heartbeat = heartbeat_settings(grace_period, heartbeat_interval)
    url = resolve_storage_url(storage_url)
    try:
        storage = open_storage(url, create=False, **heartbeat)
    except StorageMissingError:
        return (open_storage(url, **heartbeat) if create else None), local, fingerprint
    exists, stored = stored_fingerprint(storage, spec.name)
    if exists:
        check_same_landscape(stored_spec_dict(storage, spec.name), spec)
        check_fingerprint(stored, fingerprint, str(data.train_path.parent))
    return storage, local, fingerprint


def run_landscape(
    spec: LandscapeSpec,
    storage_url: str | None = None,
    artifact_uri: str | None = None,
    workers: int = 1,
    on_event: EventCallback | None = None,
    execution: Execution | None = None,
    poll_seconds: float = 1.0,
    heartbeat_interval: int | None = None,
    grace_period: int | None = None,
    on_phase_complete: PhaseCompleted | None = None,
) -> None:
    """Drive ``spec`` to completion (resuming whatever the storage holds); see the module docstring.

    ``execution`` overrides the spec's execution settings on this machine (dataset folder, device, members per
    worker, compile). Everything is validated first (:func:`prepare_landscape`).
    ``heartbeat_interval`` / ``grace_period`` (seconds) override the storage defaults: a RUNNING trial whose worker
    has not beaten for ``grace_period`` is failed and its configuration queued again. ``on_phase_complete(study)``
    runs whenever this run completes a phase (the CLI writes optuna-dashboard's note there).
    """
    _check_not_tuning(spec)
    storage_url = resolve_storage_url(storage_url)
    artifact_uri = check_artifact_uri(artifact_uri)  # before the storage is created
    storage, local, fingerprint = prepare_landscape(spec, storage_url, execution, grace_period, heartbeat_interval)
    storage.outage_seconds = local.worker.storage_outage_seconds
    execution = Execution.of(local)
    store = open_artifact_store(artifact_uri)
    emit = on_event if on_event is not None else _ignore_event
    if spec.phases.calibrate:
        from gcrl_hpo.orchestration.calibration import calibrate

        calibrate(local, storage, lambda step, total, success: emit(CalibrationProgress(step, total, success)))
    phase, finished = advance(storage, spec, store, fingerprint, on_phase_complete)
    started = time.time()
    _report(on_event, storage, spec, phase, started, finished)
    processes: list[multiprocessing.Process] = []
    ctx = WorkerContext(storage, store, execution=execution) if workers <= 1 else None
    stop = ctx.stop if ctx is not None else STOP
    try:
        if workers > 1:
            heartbeat = heartbeat_settings(grace_period, heartbeat_interval)
            processes = _start_worker_processes(workers, spec.name, storage_url, artifact_uri, execution, heartbeat)
        while not finished:
            completed = work_once(ctx, spec.name, emit) if ctx is not None else 0
            new_phase, finished = _manage_once(storage, spec, store, phase, ctx is None, stop, on_phase_complete)
            if new_phase != phase:
                phase, started = new_phase, time.time()
            _report(on_event, storage, spec, phase, started, finished)
            if not completed and not finished:
                _wait_for_work(processes, stop, poll_seconds)
    finally:
        _stop_worker_processes(processes)
        if ctx is not None:
            ctx.close()


def heartbeat_settings(grace_period: int | None, heartbeat_interval: int | None) -> dict[str, Any]:
    """The storage's heartbeat keyword arguments: ``grace_period`` always, ``heartbeat_interval`` when given."""
    heartbeat: dict[str, Any] = {"grace_period": grace_period}
    if heartbeat_interval is not None:
        heartbeat["heartbeat_interval"] = heartbeat_interval
    return heartbeat


def _check_not_tuning(spec: LandscapeSpec) -> None:
    """Refuse a tuning study's spec: ``gcrl-hpo tune`` drives those."""
    if spec.tuning is not None:
        raise GcrlHpoError(
            f"spec {spec.name!r} has a [tuning] table: it is a tuning study, which `gcrl-hpo tune` drives (its "
            "sampler proposes the configurations); `run` trains a landscape's fixed design. Fix: gcrl-hpo tune SPEC"
        )


def _ignore_event(event: Event) -> None:
    """The event callback when the caller gave none."""


def _report(
    on_event: EventCallback | None, storage: Any, spec: LandscapeSpec, phase: int, started: float, finished: bool
) -> None:
    """Send ``phase``'s status (begun at ``started``) to ``on_event``, if there is one (the status costs a few
    storage reads)."""
    if on_event is not None:
        on_event(StatusChanged(phase_status(storage, spec, phase, started), finished))


def _manage_once(
    storage: Any,
    spec: LandscapeSpec,
    store: Any,
    phase: int,
    fail_stale_trials: bool,
    stop: StopRequest,
    on_phase_complete: PhaseCompleted | None,
) -> tuple[int, bool]:
    """One round of managing: fail ``phase``'s stale trials (with ``fail_stale_trials``), complete phases and chain
    the next; returns :func:`advance`'s ``(open phase, finished)``. A stop (SIGTERM / SIGHUP within
    stop_on_signals) waits for the manager's writes, then raises."""
    with stop.deferred():
        if fail_stale_trials:
            fail_stale(storage, optuna.load_study(study_name=spec.study_name(phase), storage=storage))
        new_phase, finished = advance(storage, spec, store, on_phase_complete=on_phase_complete)
    stop.check()
    return new_phase, finished


def _wait_for_work(processes: list[multiprocessing.Process], stop: StopRequest, poll_seconds: float) -> None:
    """Wait ``poll_seconds`` before the next round; raises when every local worker process has exited or on a
    stop."""
    if processes and not any(p.is_alive() for p in processes):
        raise RuntimeError("every local worker process exited before the landscape was complete")
    if stop.wait(poll_seconds):
        raise stop.error()


def _start_worker_processes(
    workers: int, name: str, storage_url: str, artifact_uri: str, execution: Execution, heartbeat: dict
) -> list[multiprocessing.Process]:
    """``workers`` local worker processes (spawned), the machine's CPU threads shared out among them."""
    mp = multiprocessing.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    args = (name, storage_url, artifact_uri, execution, heartbeat, threads, os.getpid())
    processes = [mp.Process(target=_worker_process, args=args, daemon=True) for _ in range(workers)]
    for process in processes:
        process.start()
    return processes


def _stop_worker_processes(processes: list[multiprocessing.Process]) -> None:
    """Stop the local workers: SIGTERM (they snapshot and release their claimed trials; Ctrl-C reaches them too),
    30 s each to do so, then terminate."""
    for process in processes:
        if process.is_alive():
            os.kill(process.pid, signal.SIGTERM)
    for process in processes:
        process.join(timeout=30)
        if process.is_alive():
            process.terminate()
