"""``gcrl-hpo submit``: a landscape on SLURM through submitit, as one manager job and an array of N worker jobs.

Everything is checked on the submitting machine before anything is submitted (:func:`submit_landscape`): the storage
and artifact URLs are required (a local SQLite file is no use to cluster nodes, so it is refused unless the jobs run
on this machine, ``executor="local"``), the spec, the dataset files and the execution settings go through
:func:`~gcrl_hpo.orchestration.runner.prepare_landscape`, the storage is opened and the artifact store is written to and
read back. Then the landscape is created or resumed in the storage (:func:`~gcrl_hpo.orchestration.manager.advance`;
a calibrating spec is calibrated by the manager job instead), and the jobs are submitted:

* the **manager** (:class:`~gcrl_hpo.orchestration.slurm_jobs.ManagerJob`,
  :func:`~gcrl_hpo.orchestration.slurm_jobs.manage_landscape`) runs the phase manager loop only: it fails stale
  trials (their configurations go back to the queue), completes phases and enqueues the next, until the landscape is
  complete. It trains nothing (unless the spec asks for calibration) and needs no GPU.
* the **workers** (:class:`~gcrl_hpo.orchestration.slurm_jobs.WorkerJob`), a job array of N, each run
  :func:`~gcrl_hpo.orchestration.worker.run_worker` with this machine's execution settings (dataset folder, device,
  members per worker) against ``open_storage(url, create=False)``, until the landscape is complete.

How the jobs stop and are requeued at a time limit: :mod:`gcrl_hpo.orchestration.slurm_jobs`. What each job asks of
SLURM and its sbatch script: :mod:`gcrl_hpo.orchestration.slurm_resources`. The checks before anything is submitted:
:mod:`gcrl_hpo.orchestration.submit_checks`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.execution import Execution
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.events import (
    EventCallback,
    StatusChanged,
)
from gcrl_hpo.orchestration.manager import PhaseCompleted, advance, landscape_complete, stored_fingerprint
from gcrl_hpo.orchestration.runner import heartbeat_settings, phase_status, prepare_landscape
from gcrl_hpo.orchestration.slurm_jobs import ManagerJob, WorkerJob
from gcrl_hpo.orchestration.slurm_queue import job_ended
from gcrl_hpo.orchestration.slurm_resources import (
    Resources,
    make_executor,
    manager_parameters,
    preview_sbatch_script,
    worker_parameters,
)
from gcrl_hpo.orchestration.submit_checks import (
    SubmitError,
    check_artifact_store,
    check_device_name,
    check_submit_urls,
)
from gcrl_hpo.storage.artifacts import check_artifact_uri
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.urls import mask_password

__all__ = [
    "Submission",
    "submit_landscape",
    "wait_for_submission",
]


@dataclass
class Submission:
    """What :func:`submit_landscape` did: the jobs (submitit ``Job`` objects; none when the landscape was already
    complete or for a dry run), where their logs go, and the storage they work on."""

    landscape: str
    executor: str
    folder: Path
    storage_url: str
    artifact_uri: str
    workers_requested: int
    phase: int | None
    finished: bool
    manager: Any = None
    workers: list[Any] = field(default_factory=list)
    scripts: dict[str, str] = field(default_factory=dict)

    @property
    def jobs(self) -> list[Any]:
        return ([self.manager] if self.manager is not None else []) + list(self.workers)

    @property
    def manager_id(self) -> str | None:
        return None if self.manager is None else str(self.manager.job_id)

    @property
    def worker_ids(self) -> list[str]:
        return [str(job.job_id) for job in self.workers]

    @property
    def array_id(self) -> str | None:
        """The SLURM array's job id (``<id>`` of ``<id>_<i>``); ``None`` for local jobs or a single worker."""
        ids = self.worker_ids
        if self.executor != "slurm" or len(ids) < 2:
            return None
        return ids[0].split("_", 1)[0]


@dataclass(frozen=True)
class _Jobs:
    """What every job of one submission shares: the landscape, the URLs, this machine's execution settings."""

    spec: LandscapeSpec
    storage_url: str
    artifact_uri: str
    execution: Execution
    heartbeat: dict[str, Any]
    fingerprint: dict[str, Any] | None
    poll_seconds: float
    on_event: EventCallback | None

    def build(
        self, resources: Resources, executor: str, workers: int, on_phase_complete: PhaseCompleted | None
    ) -> tuple[ManagerJob, list[WorkerJob]]:
        """The manager job and ``workers`` worker jobs."""
        if executor == "local":
            threads = resources.cpus_per_worker or max(1, (os.cpu_count() or 1) // workers)
        else:
            threads = resources.cpus_per_worker
        manager = ManagerJob(
            spec=self.spec.to_dict(),
            storage_url=self.storage_url,
            artifact_uri=self.artifact_uri,
            execution=self.execution,
            heartbeat=self.heartbeat,
            fingerprint=self.fingerprint,
            poll_seconds=self.poll_seconds,
            on_event=self.on_event,
            on_phase_complete=on_phase_complete,
        )
        worker = WorkerJob(
            landscape=self.spec.name,
            storage_url=self.storage_url,
            artifact_uri=self.artifact_uri,
            execution=self.execution,
            heartbeat=self.heartbeat,
            threads=threads,
            stop_deadline_s=max(5.0, resources.signal_delay_s / 2),
            on_event=self.on_event,
        )
        return manager, [dataclasses.replace(worker) for _ in range(workers)]


def submit_landscape(
    spec: LandscapeSpec,
    workers: int,
    resources: Resources | None = None,
    storage_url: str | None = None,
    artifact_uri: str | None = None,
    execution: Execution | None = None,
    folder: str | Path = "logs",
    executor: str = "slurm",
    heartbeat_interval: int | None = None,
    grace_period: int | None = None,
    poll_seconds: float = 2.0,
    dry_run: bool = False,
    on_event: EventCallback | None = None,
    on_phase_complete: PhaseCompleted | None = None,
    manager: bool = True,
) -> Submission:
    """Validate, create or resume the landscape, and submit its manager and ``workers`` worker jobs.

    ``manager=False`` submits the workers only (to join a landscape whose manager runs already: the storage must hold
    it); ``workers=0`` the manager only (to replace a dead one).

    Order: the URLs (required; SQLite only with ``executor="local"``), the resources and device, then
    :func:`~gcrl_hpo.orchestration.runner.prepare_landscape` (spec, execution, dataset files and fingerprint; storage
    opened, identity compared with a stored landscape), then the artifact store (a probe object written, read and
    removed). Any failure raises before anything is written to the storage or submitted. ``dry_run`` stops there and
    returns the scripts SLURM would get (``Submission.scripts``). Otherwise the landscape is created or resumed in the
    storage (unless it calibrates: the manager job does that), and, unless it is already complete, the manager job and
    the worker array are submitted. ``on_event`` is pickled into the jobs (it must be importable there) and renders
    their events into the job logs; so is ``on_phase_complete`` (run when a phase completes, e.g. the dashboard
    note).

    Raises :class:`SubmitError` (and the storage's, spec's and data's own errors), all naming the fix.
    """
    resources = resources or Resources()
    execution = execution or Execution()
    storage_url, artifact_uri = _check_request(spec, workers, resources, storage_url, artifact_uri, execution,
                                               executor, manager)  # fmt: skip
    storage, fingerprint, store = _open_landscape(
        spec, storage_url, artifact_uri, execution, executor, grace_period, heartbeat_interval, dry_run, manager
    )
    folder = Path(folder).expanduser().absolute()
    calibrates = _calibrates(spec, storage)
    manager_params = manager_parameters(resources, spec.name, calibrates)
    worker_params = worker_parameters(resources, spec.name)
    submission = Submission(
        landscape=spec.name,
        executor=executor,
        folder=folder,
        storage_url=storage_url,
        artifact_uri=artifact_uri,
        workers_requested=workers,
        phase=None,
        finished=False,
    )
    if executor == "slurm":
        submission.scripts = _previews(folder, manager_params if manager else None, worker_params, workers)
    if dry_run:
        return submission
    if not calibrates:
        submission.phase, submission.finished = advance(storage, spec, store, fingerprint, on_phase_complete)
        if submission.finished:
            return submission

    heartbeat = heartbeat_settings(grace_period, heartbeat_interval)
    jobs = _Jobs(spec, storage_url, artifact_uri, execution, heartbeat, fingerprint, poll_seconds, on_event)
    manager_job, worker_jobs = jobs.build(resources, executor, workers, on_phase_complete)
    submission.manager, submission.workers = _submit_jobs(
        executor, folder, resources, manager_job if manager else None, manager_params, worker_jobs, worker_params
    )
    return submission


def _open_landscape(
    spec: LandscapeSpec,
    storage_url: str,
    artifact_uri: str,
    execution: Execution,
    executor: str,
    grace_period: int | None,
    heartbeat_interval: int | None,
    dry_run: bool,
    manager: bool,
) -> tuple[Any, dict[str, Any], Any]:
    """Check the landscape on this machine and open what the submission works on: returns ``(storage, fingerprint,
    artifact store)`` (the storage is ``None`` for a dry run of a new landscape; it is created only when the manager
    is submitted for real). Without the manager, the storage must hold the landscape already."""
    # The submitting machine (a login node) need not have the workers' device: its device is checked by each worker.
    here = execution if executor == "local" else dataclasses.replace(execution, device="cpu")
    check_artifact_uri(artifact_uri)  # before the storage is created; the store is probed once it is
    storage, _, fingerprint = prepare_landscape(
        spec, storage_url, here, grace_period, heartbeat_interval, create=not dry_run and manager
    )
    if not manager and (storage is None or not stored_fingerprint(storage, spec.name)[0]):
        raise SubmitError(
            f"--workers-only: landscape {spec.name!r} is not in the storage {mask_password(storage_url)} yet, so "
            "there is nothing to join. Fix: submit its manager first (gcrl-hpo submit SPEC --manager-only), or the "
            "whole landscape (gcrl-hpo submit SPEC --workers N)"
        )
    return storage, fingerprint, check_artifact_store(artifact_uri)


def _calibrates(spec: LandscapeSpec, storage: Any) -> bool:
    """Whether the manager job calibrates the phases: the spec asks for it and the storage holds no phase steps."""
    from gcrl_hpo.orchestration.calibration import stored_phase_steps

    return spec.phases.calibrate and (storage is None or stored_phase_steps(storage, spec.name) is None)


def _submit_jobs(
    executor: str,
    folder: Path,
    resources: Resources,
    manager_job: ManagerJob | None,
    manager_params: dict,
    worker_jobs: list[WorkerJob],
    worker_params: dict,
) -> tuple[Any, list[Any]]:
    """Submit the manager job (unless ``None``) and the worker jobs as one array (if any); returns the submitit
    ``(manager job or None, worker jobs)``."""
    manager = None
    workers: list[Any] = []
    if manager_job is not None:
        manager = make_executor(executor, folder, manager_params, resources).submit(manager_job)
    if worker_jobs:
        worker_executor = make_executor(executor, folder, worker_params, resources)
        workers = list(worker_executor.submit_array(worker_jobs))
    return manager, workers


def _check_request(
    spec: LandscapeSpec,
    workers: int,
    resources: Resources,
    storage_url: str | None,
    artifact_uri: str | None,
    execution: Execution,
    executor: str,
    manager: bool,
) -> tuple[str, str]:
    """Check what a submission asks for before anything is opened: the resources, the worker count, the URLs
    (returned resolved) and the workers' device name."""
    resources.check(executor)
    if not isinstance(workers, int) or workers < 0 or (workers == 0 and not manager):
        raise SubmitError(f"--workers {workers!r}: must be ≥ 1 (or 0 with the manager only: --manager-only)")
    storage_url, artifact_uri = check_submit_urls(storage_url, artifact_uri, executor)
    wanted = execution.over(Execution.of(spec))
    check_device_name(str(wanted.device), resources.gpus_per_worker, executor)
    return storage_url, artifact_uri


def _previews(folder: Path, manager_params: dict | None, worker_params: dict, workers: int) -> dict[str, str]:
    """The sbatch scripts SLURM would get: the manager's (unless ``manager_params`` is ``None``) and the worker
    array's (``workers`` > 0)."""
    scripts = {}
    if manager_params is not None:
        scripts["manager"] = preview_sbatch_script(folder, manager_params)
    if workers:
        scripts["workers"] = preview_sbatch_script(folder, worker_params, array_size=workers)
    return scripts


def wait_for_submission(
    submission: Submission,
    poll_seconds: float = 5.0,
    on_event: EventCallback | None = None,
    linger_seconds: float = 120.0,
) -> bool:
    """Wait until the landscape is complete and its jobs have ended (``True``), or every job ended first
    (``False``). Once complete, jobs still running after ``linger_seconds`` (e.g. a scheduler that reports late) are
    not waited for. ``on_event`` gets the open phase's status events, as
    :func:`~gcrl_hpo.orchestration.slurm_jobs.manage_landscape` sends them."""
    storage = open_storage(submission.storage_url, create=False)
    spec = None
    started = time.time()
    completed_at: float | None = None
    last: tuple[Any, ...] | None = None
    while True:
        try:
            complete = landscape_complete(storage, submission.landscape)
        except KeyError:  # Optuna's "Record does not exist": a study or trial being created as we read; poll again
            time.sleep(poll_seconds)
            continue
        jobs_done = all(job_ended(job) for job in submission.jobs)
        if on_event is not None:
            from gcrl_hpo.orchestration.manager import load_landscape_spec, open_phase

            try:
                spec = spec or load_landscape_spec(storage, submission.landscape)
            except GcrlHpoError:
                spec = None  # a calibrating manager has not created the landscape yet
            if spec is not None:
                try:
                    phase = open_phase(storage, submission.landscape) or spec.num_phases
                    status = phase_status(storage, spec, phase, started)
                except KeyError:  # as above: read again at the next poll
                    status = None
                if status is not None:
                    key = (status.phase, status.complete, status.running, status.waiting, status.failed, complete)
                    if key != last:
                        last = key
                        on_event(StatusChanged(status, complete))
        if complete:
            completed_at = completed_at or time.monotonic()
            if jobs_done or time.monotonic() - completed_at > linger_seconds:
                return True
        elif jobs_done:
            return False
        time.sleep(poll_seconds)
