"""``gcrl-hpo submit``: a landscape on SLURM through submitit, as one manager job and an array of N worker jobs.

Everything is checked on the submitting machine before anything is submitted (:func:`submit_landscape`): the storage
and artifact URLs are required (a local SQLite file is no use to cluster nodes, so it is refused unless the jobs run
on this machine, ``executor="local"``), the spec, the dataset files and the execution settings go through
:func:`~gcrl_hpo.orchestration.runner.prepare_landscape`, the storage is opened and the artifact store is written to and
read back. Then the landscape is created or resumed in the storage (:func:`~gcrl_hpo.orchestration.manager.advance`;
a calibrating spec is calibrated by the manager job instead), and the jobs are submitted:

* the **manager** (:class:`ManagerJob`, :func:`manage_landscape`) runs the phase manager loop only: it fails stale
  trials (their configurations go back to the queue), completes phases and enqueues the next, until the landscape is
  complete. It trains nothing (unless the spec asks for calibration) and needs no GPU.
* the **workers** (:class:`WorkerJob`), a job array of N, each run :func:`~gcrl_hpo.orchestration.worker.run_worker`
  with this machine's execution settings (dataset folder, device, members per worker) against
  ``open_storage(url, create=False)``, until the landscape is complete.

How the jobs stop and are requeued at a time limit: :mod:`gcrl_hpo.orchestration.slurm_jobs`.
"""

from __future__ import annotations

import dataclasses
import io
import os
import shlex
import sys
import time
import uuid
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
from gcrl_hpo.orchestration.runner import phase_status, prepare_landscape
from gcrl_hpo.orchestration.slurm_jobs import ManagerJob, WorkerJob, manage_landscape
from gcrl_hpo.orchestration.slurm_queue import job_ended
from gcrl_hpo.storage.artifacts import check_artifact_uri, open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.urls import (
    ARTIFACTS_ENV,
    STORAGE_ENV,
    mask_password,
    resolve_artifact_uri,
    resolve_storage_url,
    storage_kind,
)

__all__ = [
    "EXECUTORS",
    "ManagerJob",
    "Resources",
    "SubmitError",
    "Submission",
    "WorkerJob",
    "check_submit_urls",
    "make_executor",
    "manage_landscape",
    "manager_parameters",
    "preview_sbatch_script",
    "sbatch_script",
    "submit_landscape",
    "wait_for_submission",
    "worker_parameters",
]

#: The submitit executors ``submit`` can use: SLURM, or processes on this machine (for tests and single machines).
EXECUTORS = ("slurm", "local")


_DEVICE_KINDS = ("cpu", "cuda", "mps", "xpu")


class SubmitError(GcrlHpoError):
    """A submission that cannot work as asked; the message names the setting and the fix. Nothing was submitted."""


# ---------------------------------------------------------------------------------------------------------------------
# Resources and the scheduler parameters


@dataclass(frozen=True)
class Resources:
    """What each job asks the scheduler for.

    Attributes:
        partition: the SLURM partition (required for the SLURM executor).
        time_minutes: each job's time limit; a worker reaching it is requeued (see the module docstring).
        gpus_per_worker: GPUs per worker job (``--gpus-per-node``); the manager gets none unless it calibrates.
        cpus_per_worker: CPUs per worker job (``--cpus-per-task``), also the worker's torch threads.
        mem_gb: memory per worker job in GB (``--mem``).
        account, qos: SLURM ``--account`` / ``--qos``.
        signal_delay_s: seconds before the time limit at which SLURM sends ``USR2`` (``--signal=USR2@<s>``).
        max_requeues: how many times a job that reached its time limit is requeued (submitit's ``max_num_timeout``;
            a preemption does not count).
    """

    partition: str | None = None
    time_minutes: int = 240
    gpus_per_worker: int = 0
    cpus_per_worker: int | None = None
    mem_gb: float | None = None
    account: str | None = None
    qos: str | None = None
    signal_delay_s: int = 120
    max_requeues: int = 10

    def check(self, executor: str) -> None:
        """Refuse settings no scheduler accepts (:class:`SubmitError` naming the option)."""
        if executor not in EXECUTORS:
            raise SubmitError(f"--executor {executor!r}: use one of {', '.join(EXECUTORS)}")
        if executor == "slurm" and not self.partition:
            raise SubmitError("the SLURM executor needs a partition: pass --slurm-partition NAME (see `sinfo -s`)")
        if not isinstance(self.time_minutes, int) or self.time_minutes < 1:
            raise SubmitError(f"--time {self.time_minutes!r}: must be a whole number of minutes ≥ 1")
        if self.gpus_per_worker < 0:
            raise SubmitError(f"--gpus-per-worker {self.gpus_per_worker}: must be ≥ 0")
        if self.cpus_per_worker is not None and self.cpus_per_worker < 1:
            raise SubmitError(f"--cpus-per-worker {self.cpus_per_worker}: must be ≥ 1")
        if self.mem_gb is not None and not self.mem_gb > 0:
            raise SubmitError(f"--mem-gb {self.mem_gb}: must be > 0")
        if self.max_requeues < 0:
            raise SubmitError(f"--max-requeues {self.max_requeues}: must be ≥ 0")
        if not 0 < self.signal_delay_s < 60 * self.time_minutes:
            raise SubmitError(
                f"--signal-delay {self.signal_delay_s}: must be > 0 and shorter than the time limit (--time "
                f"{self.time_minutes} = {60 * self.time_minutes} s), so a worker is warned before it is killed. Fix: "
                "pass a longer --time or a shorter --signal-delay"
            )


def _mem(mem_gb: float) -> str:
    return f"{int(mem_gb)}GB" if mem_gb == int(mem_gb) else f"{int(mem_gb * 1024)}MB"


def _slurm_common(resources: Resources, job_name: str) -> dict[str, Any]:
    params: dict[str, Any] = {
        "job_name": job_name,
        "partition": resources.partition,
        "time": resources.time_minutes,
        "signal_delay_s": resources.signal_delay_s,
        # submitit requeues with `scontrol requeue`, which clusters with JobRequeue=0 refuse for a job without it.
        "additional_parameters": {"requeue": True},
        "setup": ["export MUJOCO_GL=${MUJOCO_GL:-egl}"],
    }
    if resources.account:
        params["account"] = resources.account
    if resources.qos:
        params["qos"] = resources.qos
    return params


def worker_parameters(resources: Resources, landscape: str) -> dict[str, Any]:
    """The SLURM parameters (submitit's ``SlurmExecutor.update_parameters`` names) of the worker array."""
    params = _slurm_common(resources, f"gcrl-hpo-worker-{landscape}")
    if resources.cpus_per_worker:
        params["cpus_per_task"] = resources.cpus_per_worker
    if resources.gpus_per_worker:
        params["gpus_per_node"] = resources.gpus_per_worker
    if resources.mem_gb:
        params["mem"] = _mem(resources.mem_gb)
    return params


def manager_parameters(resources: Resources, landscape: str, calibrates: bool = False) -> dict[str, Any]:
    """The SLURM parameters of the manager job: one CPU, no GPU; a worker's resources when it calibrates."""
    if calibrates:
        params = worker_parameters(resources, landscape)
        params["job_name"] = f"gcrl-hpo-manager-{landscape}"
        return params
    params = _slurm_common(resources, f"gcrl-hpo-manager-{landscape}")
    params["cpus_per_task"] = 1
    params["mem"] = "4GB"
    return params


def make_executor(kind: str, folder: str | Path, parameters: dict[str, Any], resources: Resources) -> Any:
    """A submitit executor for ``kind`` (``slurm`` or ``local``) with ``parameters`` (SLURM names) applied.

    The local executor takes what it understands of them: the time limit (``timeout_min``), the signal delay and
    the GPUs (``CUDA_VISIBLE_DEVICES=0..G-1`` for every job). A SLURM executor needs ``srun`` on this machine.
    """
    import submitit

    folder = Path(folder).expanduser().absolute()
    if kind == "slurm":
        try:
            executor = submitit.SlurmExecutor(folder=folder, max_num_timeout=resources.max_requeues)
        except RuntimeError as err:
            raise SubmitError(
                f"cannot submit to SLURM from this machine: {err}. Fix: run `gcrl-hpo submit` on a SLURM login node "
                "(sbatch and srun on PATH), or pass --executor local to run the jobs here"
            ) from None
        executor.update_parameters(**parameters)
        return executor
    if kind == "local":
        executor = submitit.LocalExecutor(folder=folder, max_num_timeout=resources.max_requeues)
        executor.update_parameters(
            timeout_min=parameters["time"],
            signal_delay_s=parameters["signal_delay_s"],
            gpus_per_node=parameters.get("gpus_per_node", 0),
        )
        return executor
    raise SubmitError(f"--executor {kind!r}: use one of {', '.join(EXECUTORS)}")


def sbatch_script(executor: Any, array_size: int | None = None) -> str:
    """The sbatch script submitit writes for ``executor`` (a ``SlurmExecutor``), submitting nothing.

    ``array_size``: the script of a job array of that many tasks, as ``SlurmExecutor`` writes for an array
    submission (``#SBATCH --array=0-<n-1>%<n>``, per-task log files).
    """
    from submitit.slurm.slurm import _make_sbatch_string

    parameters = dict(executor.parameters)
    if array_size is not None and array_size > 1:
        parameters["map_count"] = array_size
    return _make_sbatch_string(command=executor._submitit_command_str, folder=executor.folder, **parameters)


def _preview_command(folder: Path) -> str:
    return " ".join([shlex.quote(sys.executable), "-u -m submitit.core._submit", shlex.quote(str(folder))])


def preview_sbatch_script(folder: str | Path, parameters: dict[str, Any], array_size: int | None = None) -> str:
    """The sbatch script :func:`sbatch_script` gives, built without a SLURM executor (no ``srun`` needed here)."""
    from submitit.slurm.slurm import _make_sbatch_string

    folder = Path(folder).expanduser().absolute()
    parameters = dict(parameters)
    if array_size is not None and array_size > 1:
        parameters["map_count"] = array_size
    return _make_sbatch_string(command=_preview_command(folder), folder=folder, **parameters)


# ---------------------------------------------------------------------------------------------------------------------
# Submitting


def check_submit_urls(storage_url: str | None, artifact_uri: str | None, executor: str) -> tuple[str, str]:
    """The storage URL and artifact URI every job will use, resolved; both are required (given or from
    ``GCRL_HPO_STORAGE`` / ``GCRL_HPO_ARTIFACTS``), and a SQLite storage only for the local executor."""
    storage_url = storage_url or os.environ.get(STORAGE_ENV) or None
    if storage_url is None:
        raise SubmitError(
            "submit needs a storage every job can reach: pass --storage postgresql://user:password@host:5432/database "
            f"(or set {STORAGE_ENV}); the default SQLite file gcrl-hpo-data/gcrl_hpo.db lives on this machine only"
        )
    url = resolve_storage_url(storage_url)
    if storage_kind(url) == "sqlite" and executor != "local":
        raise SubmitError(
            f"the storage {mask_password(url)} is a SQLite file, which SLURM jobs cannot share: it lives on this "
            "machine's disk (other nodes cannot open it, and SQLite's locking is unsafe over network filesystems). "
            "Fix: pass --storage postgresql://user:password@host:5432/database (a server the compute nodes reach), "
            "or --executor local to run the jobs on this machine"
        )
    artifact_uri = artifact_uri or os.environ.get(ARTIFACTS_ENV) or None
    if artifact_uri is None:
        raise SubmitError(
            "submit needs an artifact store every job can reach: pass --artifacts with a folder on a filesystem the "
            f"compute nodes share, or s3://bucket/prefix (or set {ARTIFACTS_ENV})"
        )
    return url, resolve_artifact_uri(artifact_uri)


def _check_artifact_store(uri: str) -> Any:
    """Open the artifact store and write, read back and remove a probe object: a store the jobs could not use fails
    here, before anything is submitted."""
    from gcrl_hpo.storage.artifacts import ArtifactError

    store = open_artifact_store(uri)
    probe = f"gcrl-hpo-submit-probe-{uuid.uuid4().hex}"
    body = b"gcrl-hpo submit: the artifact store is reachable"
    try:
        store.write(probe, io.BytesIO(body))
        try:
            with store.open_reader(probe) as reader:
                if reader.read() != body:
                    raise OSError("the object read back differs from the one written")
        finally:
            store.remove(probe)
    except Exception as err:  # noqa: BLE001 - OSError, botocore's errors, …: all mean the jobs cannot use it
        reason = " ".join(str(err).split()) or type(err).__name__
        raise ArtifactError(
            f"the artifact store {uri} cannot be used: writing a probe object failed ({reason}). Fix: pass a writable "
            "folder on a shared filesystem or a reachable s3://bucket/prefix as --artifacts"
        ) from None
    return store


def _check_device_name(device: str, gpus: int, executor: str) -> None:
    kind, _, index = device.partition(":")
    if kind not in _DEVICE_KINDS or (index and not index.isdigit()):
        raise SubmitError(f"device {device!r} is not a torch device gcrl-hpo knows: use cpu, cuda, cuda:<i>, mps, xpu")
    if kind == "cuda" and gpus < 1:
        raise SubmitError(
            f"the workers train on {device!r} but get no GPU: pass --gpus-per-worker 1 (or more), or --device cpu"
        )
    if kind == "cuda" and index and int(index) >= gpus:
        raise SubmitError(f"device {device!r} needs at least {int(index) + 1} GPUs per worker (--gpus-per-worker)")
    if executor == "slurm" and kind in ("mps", "xpu"):
        raise SubmitError(f"device {device!r}: SLURM jobs here ask for CUDA GPUs (--gpus-per-node); use cuda or cpu")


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
    store = _check_artifact_store(artifact_uri)

    folder = Path(folder).expanduser().absolute()
    heartbeat: dict[str, Any] = {"grace_period": grace_period}
    if heartbeat_interval is not None:
        heartbeat["heartbeat_interval"] = heartbeat_interval
    from gcrl_hpo.orchestration.calibration import stored_phase_steps

    calibrates = spec.phases.calibrate and (storage is None or stored_phase_steps(storage, spec.name) is None)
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

    jobs = _Jobs(spec, storage_url, artifact_uri, execution, heartbeat, fingerprint, poll_seconds, on_event)
    manager_job, worker_jobs = jobs.build(resources, executor, workers, on_phase_complete)
    if manager:
        submission.manager = make_executor(executor, folder, manager_params, resources).submit(manager_job)
    if worker_jobs:
        worker_executor = make_executor(executor, folder, worker_params, resources)
        submission.workers = list(worker_executor.submit_array(worker_jobs))
    return submission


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
    _check_device_name(str(wanted.device), resources.gpus_per_worker, executor)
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
    not waited for. ``on_event`` gets the open phase's status events, as :func:`manage_landscape` sends them."""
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
