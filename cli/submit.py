"""``gcrl-hpo submit``: a landscape on SLURM (or local processes) through submitit: a manager and N workers."""

from __future__ import annotations

import time
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import (
    DatasetDirOption,
    DeviceOption,
    MembersOption,
    execution_from_options,
    landscape_table,
)
from gcrl_hpo.orchestration.events import (
    CalibrationProgress,
    Event,
    JobRequeued,
    JobStarted,
    JobStopped,
    SnapshotRefused,
    SnapshotWritten,
    StatusChanged,
    TrialResumed,
    TrialsClaimed,
    TrialsCompleted,
    TrialsReleased,
)

StorageOption = typer.Option(
    None,
    "--storage",
    envvar="GCRL_HPO_STORAGE",
    help="Optuna storage URL every job reaches (required): postgresql://user:password@host:5432/database.",
    show_default=False,
)
ArtifactsOption = typer.Option(
    None,
    "--artifacts",
    envvar="GCRL_HPO_ARTIFACTS",
    help="Artifact store every job reaches (required): a folder on a shared filesystem, or s3://bucket/prefix.",
    show_default=False,
)


class ExecutorKind(str, Enum):
    slurm = "slurm"
    local = "local"


def _job_line(event: Event) -> str | None:
    """One log line for a job's event, or ``None`` for the events a job log leaves out."""
    match event:
        case JobStarted():
            return f"gcrl-hpo {event.role} of landscape {event.landscape} started (pid {event.pid})"
        case StatusChanged(status=status, finished=finished):
            return (
                f"phase {status.phase}: {status.configs_done}/{status.design_size} configurations done, "
                f"{status.running} running, {status.waiting} waiting, {status.failed} failed"
                + (" — landscape complete" if finished else "")
            )
        case TrialsClaimed():
            return f"phase {event.phase}: claimed trials {event.trials}"
        case TrialsCompleted():
            return f"phase {event.phase}: completed trials {event.trials}"
        case TrialsReleased():
            return f"phase {event.phase}: released trials {event.trials} ({event.reason or 'worker stopped'})"
        case SnapshotWritten():
            return f"phase {event.phase}: snapshot of trials {event.trials} at step {event.step:,}"
        case TrialResumed():
            return f"phase {event.phase}: trial {event.trial} resumes from step {event.step}"
        case SnapshotRefused():
            return f"phase {event.phase}: snapshot refused, trial {event.trial} starts over: {event.reason}"
        case JobStopped(role="manager"):
            return f"manager stopped ({event.reason}); a manager started again resumes where the storage stands"
        case JobStopped():
            return f"stopped ({event.reason}): claimed trials released (requeued only if SLURM requeues this job)"
        case JobRequeued():
            return f"stopping ({event.reason}): its claimed trials go back to the queue; submitit requeues this job"
        case CalibrationProgress():
            return f"calibration step {event.step:,} / {event.total:,}: success {event.success:.3f}"
    return None


def job_log(event: Event) -> None:
    """Render a job's events as plain lines in its log (runs inside the submitted jobs; pickled by reference)."""
    line = _job_line(event)
    if line is not None:
        print(f"[{time.strftime('%Y-%m-%d %H:%M:%S')}] {line}", flush=True)


def submit_command(
    spec_path: Path = typer.Argument(..., help="Landscape spec (TOML), e.g. studies/paper/<dataset>/<agent>.toml."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Worker jobs (one SLURM job array of this size), beside the manager job."
    ),
    manager_only: bool = typer.Option(
        False, "--manager-only", help="Submit the manager job alone (to replace one that died)."
    ),
    workers_only: int | None = typer.Option(
        None,
        "--workers-only",
        min=1,
        help="Submit this many worker jobs alone, to join a landscape whose manager runs already.",
        show_default=False,
    ),
    slurm_partition: str | None = typer.Option(None, "--slurm-partition", help="SLURM partition (sbatch -p)."),
    time_minutes: int = typer.Option(
        240, "--time", min=1, help="Time limit of each job in minutes; a worker reaching it is requeued."
    ),
    gpus_per_worker: int = typer.Option(0, "--gpus-per-worker", min=0, help="GPUs per worker job."),
    cpus_per_worker: int | None = typer.Option(
        None, "--cpus-per-worker", min=1, help="CPUs per worker job (also its torch threads).", show_default=False
    ),
    mem_gb: float | None = typer.Option(
        None, "--mem-gb", min=0.1, help="Memory per worker job (GB).", show_default=False
    ),
    account: str | None = typer.Option(None, "--account", help="SLURM account.", show_default=False),
    qos: str | None = typer.Option(None, "--qos", help="SLURM quality of service.", show_default=False),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    dataset_dir: str | None = DatasetDirOption,
    device: str | None = DeviceOption,
    members_per_worker: int | None = MembersOption,
    compile: bool = typer.Option(False, "--compile/--no-compile", help="torch.compile each worker's step."),
    folder: Path = typer.Option(Path("logs"), "--folder", help="submitit's folder: job scripts, pickles, logs."),
    executor: ExecutorKind = typer.Option(
        ExecutorKind.slurm, "--executor", help="slurm: sbatch; local: processes on this machine (SQLite allowed)."
    ),
    max_requeues: int = typer.Option(10, "--max-requeues", min=0, help="Requeues per job after its time limit."),
    signal_delay: int = typer.Option(
        120, "--signal-delay", min=1, help="Seconds before the time limit at which a job is told to stop (USR2)."
    ),
    dry_run: bool = typer.Option(
        False, "--dry-run", help="Check everything, print the sbatch scripts, submit nothing."
    ),
    wait: bool = typer.Option(False, "--wait/--no-wait", help="Stay until the landscape is complete."),
) -> None:
    """Submit a landscape as one manager job and a job array of N workers (submitit), after checking everything.

    The storage (PostgreSQL) and the artifact store (a shared folder or s3://) are required and checked reachable,
    and the spec, the dataset files and the execution settings are validated here before anything is written or
    submitted. Workers reaching their time limit snapshot, give their trials back and are requeued.

    Example: gcrl-hpo submit studies/paper/antmaze-medium-navigate-v0/gcivl.toml --workers 8 --storage
    postgresql://user@db/gcrl --artifacts s3://bucket/gcrl --slurm-partition gpu --time 240"""
    from gcrl_hpo.analysis.publish import PhasePublisher
    from gcrl_hpo.landscape.spec import load_spec
    from gcrl_hpo.orchestration.slurm import submit_landscape
    from gcrl_hpo.orchestration.slurm_resources import Resources

    with user_errors():
        _check_one_mode(workers, manager_only, workers_only)
        spec = load_spec(spec_path)
        resources = Resources(
            partition=slurm_partition,
            time_minutes=time_minutes,
            gpus_per_worker=gpus_per_worker,
            cpus_per_worker=cpus_per_worker,
            mem_gb=mem_gb,
            account=account,
            qos=qos,
            signal_delay_s=signal_delay,
            max_requeues=max_requeues,
        )
        submission = submit_landscape(
            spec,
            workers or workers_only or 0,
            resources,
            storage,
            artifacts,
            execution=execution_from_options(dataset_dir, device, members_per_worker, compile),
            folder=folder,
            executor=executor.value,
            dry_run=dry_run,
            on_event=job_log,
            on_phase_complete=PhasePublisher(artifacts),
            manager=not workers_only,
        )
        _report(submission, spec.name, dry_run)
        if wait and not dry_run and not submission.finished:
            _wait(submission, spec.name)


def _check_one_mode(workers: int | None, manager_only: bool, workers_only: int | None) -> None:
    """Refuse anything but exactly one of ``--workers``, ``--manager-only`` and ``--workers-only``."""
    from gcrl_hpo.errors import GcrlHpoError

    chosen = [name for name, given in (("--workers", workers), ("--manager-only", manager_only),
                                       ("--workers-only", workers_only)) if given]  # fmt: skip
    if len(chosen) != 1:
        raise GcrlHpoError(
            f"pass exactly one of --workers N (manager and workers), --manager-only or --workers-only N"
            f"{' (got ' + ', '.join(chosen) + ')' if chosen else ''}"
        )


def _report(submission: Any, name: str, dry_run: bool) -> None:
    """What was submitted: the sbatch scripts of a dry run, the table of a landscape already complete, or the jobs."""
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.urls import mask_password

    where = mask_password(submission.storage_url)
    if dry_run:
        _line(f"dry run: landscape {name} checked (spec, data, storage {where}, artifacts); nothing submitted")
        for role, script in submission.scripts.items():
            _line(f"\n# ---- {role} sbatch script ----")
            _line(script)
    elif submission.finished:
        _line(f"landscape {name} is already complete in {where}: nothing submitted")
        console.print(landscape_table(open_storage(submission.storage_url, create=False), name))
    else:
        _print_submission(submission, where)


def _wait(submission: Any, name: str) -> None:
    """Follow the submitted jobs until the landscape is complete (its table), or until every job ended (an error)."""
    from gcrl_hpo.errors import GcrlHpoError
    from gcrl_hpo.orchestration.slurm import wait_for_submission
    from gcrl_hpo.storage.rdb import open_storage

    def on_status(event: StatusChanged) -> None:
        status = event.status
        console.print(
            f"phase {status.phase}: {status.configs_done}/{status.design_size} done, {status.running} running,"
            f" {status.waiting} waiting, {status.failed} failed"
        )

    if not wait_for_submission(submission, poll_seconds=2.0, on_event=on_status):
        raise GcrlHpoError(
            f"every job of landscape {name} ended before it was complete: read the logs in "
            f"{submission.folder}; submitting again resumes it"
        )
    console.print(landscape_table(open_storage(submission.storage_url, create=False), name))
    console.print(f"landscape {name} complete")


def _line(text: str) -> None:
    console.print(text, highlight=False, markup=False, soft_wrap=True)


def _print_submission(submission: Any, where: str) -> None:
    from gcrl_hpo.storage.urls import without_password

    name = submission.landscape
    ids = submission.worker_ids
    _line(f"submitted landscape {name} with submitit's {submission.executor} executor")
    if submission.manager is not None:
        _line(f"  manager job   {submission.manager_id}")
    if submission.array_id is not None:
        _line(f"  worker array  {submission.array_id} ({ids[0]} … {ids[-1]}: {len(ids)} workers)")
    elif ids:
        _line(f"  worker jobs   {', '.join(ids)}")
    _line(f"  log folder    {submission.folder}")
    _line("follow it:")
    url, had_password = without_password(submission.storage_url)
    _line(f"  gcrl-hpo status {name} --storage '{url}'")
    if had_password:
        _line("  (with the password in PGPASSWORD or ~/.pgpass, or pass the full URL / set GCRL_HPO_STORAGE)")
    if submission.manager is not None:
        _line(f"  tail -f {submission.manager.paths.stdout}")
    if submission.workers:
        _line(f"  tail -f {submission.workers[0].paths.stdout}")
    if submission.executor == "slurm":
        array = submission.array_id or (ids[0].split("_")[0] if ids else None)
        _line(f"  squeue -j {','.join(i for i in (submission.manager_id, array) if i)}")
        if array:
            _line(f"stop the workers (each snapshots and gives its trials back to the queue): scancel {array}")
