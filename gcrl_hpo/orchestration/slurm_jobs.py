"""The jobs ``gcrl-hpo submit`` hands to submitit: the phase manager (:class:`ManagerJob`, :func:`manage_landscape`)
and the workers (:class:`WorkerJob`), and how a worker stops and is requeued at its time limit.

**Time limits.** SLURM sends ``USR2`` ``signal_delay_s`` seconds before a job's time limit (``#SBATCH
--signal=USR2@<delay>``, written by submitit). In a worker, :class:`WorkerJob` takes that signal before submitit
does: it requests the process's stop (``gcrl_hpo.orchestration.stopping.STOP``). While the worker trains, it notices the
request at its next step boundary, snapshots its trials' training state, releases them and raises ``WorkerStopped``;
anywhere else (idle, evaluating, uploading) ``WorkerStopped`` is raised at once and the claimed trials are released on
the way out. Then the job hands over to submitit's own handler, which calls :meth:`WorkerJob.checkpoint` (a fresh copy
of the job), writes it as the job's new pickle and requeues the job (``scontrol requeue``; ``--requeue`` is in the
script), at most ``max_requeues`` times. On a second signal, or when the worker has not
stopped ``stop_deadline_s`` seconds after the signal, submitit's handler runs at once: the ``SystemExit`` it raises
unwinds the worker, and :func:`~gcrl_hpo.orchestration.worker.work_once` releases the claimed trials on its way out.
SIGTERM / SIGHUP (``scancel``, SLURM's kill at the limit) stop the worker the same way but end the job without a
requeue. A worker killed outright (``SIGKILL``, a dead node) stops beating, and the manager's (or any worker's)
``fail_stale`` returns its trials to the queue one grace period after its last heartbeat. The manager job is requeued
by submitit's handler as is: it holds nothing, everything it knows is in the storage, and every step of it is
idempotent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import optuna
from submitit.helpers import Checkpointable, DelayedSubmission

from gcrl_hpo.landscape.execution import Execution
from gcrl_hpo.landscape.spec import LandscapeSpec, spec_from_dict
from gcrl_hpo.orchestration.events import (
    CalibrationProgress,
    Event,
    EventCallback,
    JobRequeued,
    JobStarted,
    JobStopped,
    StatusChanged,
)
from gcrl_hpo.orchestration.manager import PhaseCompleted, advance
from gcrl_hpo.orchestration.runner import phase_status
from gcrl_hpo.orchestration.stopping import STOP, WorkerStopped, exit_at_once, stop_on_signals
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.heartbeats import fail_stale
from gcrl_hpo.storage.rdb import open_storage

__all__ = ["ManagerJob", "WorkerJob", "manage_landscape"]


# ---------------------------------------------------------------------------------------------------------------------
# The manager loop


def manage_landscape(
    storage: Any,
    spec: LandscapeSpec,
    store: Any = None,
    fingerprint: dict[str, Any] | None = None,
    poll_seconds: float = 2.0,
    on_event: EventCallback | None = None,
    should_stop: Callable[[], bool] | None = None,
    on_phase_complete: PhaseCompleted | None = None,
) -> bool:
    """The phase manager alone: what :func:`~gcrl_hpo.orchestration.runner.run_landscape` does with N > 1 workers,
    without starting any: create or resume the landscape, return stale trials to the queue, complete phases and
    enqueue the next, until the landscape is complete (``True``) or ``should_stop()`` (``False``).

    Idempotent like :func:`~gcrl_hpo.orchestration.manager.advance`: stopped anywhere and started again (a requeued
    manager job, another machine), it resumes where the storage says the work stands.
    ``on_event`` gets a :class:`~gcrl_hpo.orchestration.events.StatusChanged` whenever the open phase's counts
    change. ``on_phase_complete(study)`` runs whenever it completes a phase.
    """
    phase, finished = advance(storage, spec, store, fingerprint, on_phase_complete)
    started = {phase: time.time()}
    last: tuple[Any, ...] | None = None

    def report() -> None:
        nonlocal last
        if on_event is None:
            return
        status = phase_status(storage, spec, phase, started[phase])
        key = (status.phase, status.complete, status.running, status.waiting, status.failed, finished)
        if key != last:
            last = key
            on_event(StatusChanged(status, finished))

    report()
    while not finished:
        if should_stop is not None and should_stop():
            return False
        time.sleep(poll_seconds)
        fail_stale(storage, optuna.load_study(study_name=spec.study_name(phase), storage=storage))
        new_phase, finished = advance(storage, spec, store, on_phase_complete=on_phase_complete)
        if new_phase != phase:
            phase = new_phase
            started[phase] = time.time()
        report()
    return True


# ---------------------------------------------------------------------------------------------------------------------
# The jobs


def _stop_on_termination() -> contextlib.AbstractContextManager[Any]:
    """SIGTERM / SIGHUP (``scancel``, SLURM's kill at the limit) stop the worker and give its trials back at once
    (``stopping.stop_on_signals``; submitit itself only logs SIGTERM). No requeue: a cancelled job stays cancelled.
    Signal handlers can only be installed from the main thread: elsewhere (a job run in a thread) nothing is."""
    if threading.current_thread() is not threading.main_thread():
        return contextlib.nullcontext()
    return stop_on_signals((signal.SIGTERM, signal.SIGHUP))


class _TimeLimitGuard:
    """In a submitit job's main thread: takes submitit's time-limit/preemption signal (``USR2``) first.

    On the signal the worker is asked to stop: while it trains (the stop request's deferred section) it snapshots and
    raises ``WorkerStopped`` at its next step boundary; anywhere else (idle, evaluating, uploading) ``WorkerStopped``
    is raised at once and the claimed trials are released on the way out. Once the worker has stopped,
    :meth:`hand_over` runs submitit's own handler (checkpoint, requeue, exit). On a second
    signal, or when the worker has not stopped within ``deadline_s``, submitit's handler runs at once from the signal
    handler (its ``SystemExit`` unwinds the worker, which releases its trials).
    """

    def __init__(self, job: WorkerJob, deadline_s: float) -> None:
        self.job = job
        self.deadline_s = deadline_s
        self.signum: int | None = None
        self.signalled_at: float | None = None
        self._submitit_handler: Callable[..., Any] | None = None

    def install(self) -> bool:
        if threading.current_thread() is not threading.main_thread() or not os.environ.get("SUBMITIT_EXECUTOR"):
            return False
        from submitit.core.job_environment import JobEnvironment

        signum = JobEnvironment._usr_sig()
        previous = signal.getsignal(signum)
        if not callable(previous):  # not running under submitit's process_job: nothing to hand over to
            return False
        self.signum, self._submitit_handler = signum, previous
        signal.signal(signum, self._on_signal)
        return True

    @property
    def signalled(self) -> bool:
        return self.signalled_at is not None

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.signalled_at is not None:
            self.hand_over(frame)  # a second signal: no more waiting
            return
        self.signalled_at = time.monotonic()
        self.job.stop_reason = f"SLURM signal {signal.Signals(signum).name}: time limit or preemption"
        already = STOP.requested
        STOP.request(self.job.stop_reason, signum)
        signal.signal(signal.SIGALRM, self._on_deadline)
        signal.setitimer(signal.ITIMER_REAL, self.deadline_s)
        if not already and not STOP.deferring:
            raise STOP.error()  # not training: stop now (work_once releases the claimed trials)

    def _on_deadline(self, signum: int, frame: Any) -> None:
        self.hand_over(frame)

    def hand_over(self, frame: Any = None) -> None:
        """Run submitit's handler: it calls :meth:`WorkerJob.checkpoint`, requeues the job and exits (raises)."""
        signal.setitimer(signal.ITIMER_REAL, 0)
        handler, self._submitit_handler = self._submitit_handler, None
        if handler is not None:
            handler(self.signum, frame)


@dataclass
class WorkerJob(Checkpointable):
    """One worker of a submitted landscape: ``run_worker`` until the landscape is complete (see the module docstring).

    Attributes:
        landscape: the landscape's name (the stored spec says what to train).
        storage_url, artifact_uri: where the landscape is (opened with ``create=False``).
        execution: this job's execution settings (dataset folder, device, members per worker, compile).
        heartbeat: ``open_storage`` keyword arguments (``heartbeat_interval``, ``grace_period``).
        threads: torch threads (``None``: torch's default).
        poll_seconds: how often an idle worker looks for work.
        stop_deadline_s: seconds a signalled worker has to stop at a step boundary before submitit takes over.
        on_event: worker events (``claimed``, ``train``, ``completed``; see ``run_worker``), e.g. for the job's log.
    """

    landscape: str
    storage_url: str
    artifact_uri: str
    execution: Execution = field(default_factory=Execution)
    heartbeat: dict[str, Any] = field(default_factory=dict)
    threads: int | None = None
    poll_seconds: float = 2.0
    stop_deadline_s: float = 60.0
    on_event: EventCallback | None = None
    stop_reason: str | None = field(default=None, compare=False, repr=False)

    def emit(self, event: Event) -> None:
        if self.on_event is not None:
            self.on_event(event)

    def fresh(self) -> WorkerJob:
        """The same job without anything this run set (what a requeued job starts as)."""
        return dataclasses.replace(self, stop_reason=None)

    def __call__(self) -> int:
        """Work until the landscape is complete; return the number of trials completed. A signalled job hands over to
        submitit's requeue and does not return."""
        import torch

        if self.threads:
            torch.set_num_threads(self.threads)
        self.emit(JobStarted("worker", self.landscape, os.getpid()))
        guard = _TimeLimitGuard(self, self.stop_deadline_s)
        guard.install()
        from gcrl_hpo.orchestration.worker import WorkerContext, run_worker

        storage = open_storage(self.storage_url, create=False, **self.heartbeat)
        ctx = WorkerContext(storage, open_artifact_store(self.artifact_uri), execution=self.execution)
        done, exit_code = 0, None
        try:
            with _stop_on_termination():
                done = run_worker(
                    ctx,
                    self.landscape,
                    poll_seconds=self.poll_seconds,
                    on_event=self.on_event,
                    is_finished=lambda: self.stop_reason is not None,
                )
        except WorkerStopped as stopped:
            # Its claimed trials are released (after a snapshot, when it stopped at a step boundary).
            done = stopped.completed or 0
            if self.stop_reason is None:  # SIGTERM / SIGHUP: scancel (or SLURM's own scontrol requeue)
                self.emit(JobStopped("worker", stopped.reason))
                exit_code = stopped.exit_code
        finally:
            ctx.close()
        # Stopped, with everything released and written: end now, without the interpreter's teardown (seconds, with
        # torch loaded), which the job's stop budget would pay for.
        if exit_code is not None:
            exit_at_once(exit_code)
        if guard.signalled:
            self.emit(JobRequeued("worker", self.stop_reason))
            try:
                guard.hand_over()  # checkpoint() → requeue → SystemExit
            except SystemExit as requeued:
                exit_at_once(requeued.code if isinstance(requeued.code, int) else 1)
        return done

    def checkpoint(self, *args: Any, **kwargs: Any) -> DelayedSubmission:
        """submitit's time-limit/preemption hook: ask the worker to stop (it snapshots and releases its trials at the
        next step boundary) and return the submission the requeued job runs: a fresh copy of this job."""
        if self.stop_reason is None:
            self.stop_reason = "checkpoint requested (time limit or preemption)"
        STOP.request(self.stop_reason)
        return DelayedSubmission(self.fresh())


@dataclass
class ManagerJob(Checkpointable):
    """The manager of a submitted landscape: calibrate if the spec asks, then :func:`manage_landscape` until complete.

    It holds nothing the storage does not: requeued at its time limit, it starts over from the storage.
    """

    spec: dict[str, Any]
    storage_url: str
    artifact_uri: str
    execution: Execution = field(default_factory=Execution)
    heartbeat: dict[str, Any] = field(default_factory=dict)
    fingerprint: dict[str, Any] | None = None
    poll_seconds: float = 2.0
    on_event: EventCallback | None = None
    on_phase_complete: PhaseCompleted | None = None

    def __call__(self) -> bool:
        """Manage the landscape until it is complete. SIGTERM / SIGHUP (``scancel``) end the job at once, exit code
        128 + the signal: a phase transition cut short is finished by the next manager, and the manager lock goes
        with the process."""
        spec = spec_from_dict(self.spec)
        if self.on_event is not None:
            self.on_event(JobStarted("manager", spec.name, os.getpid()))
        storage = open_storage(self.storage_url, create=False, **self.heartbeat)
        storage.outage_seconds = spec.worker.storage_outage_seconds
        store = open_artifact_store(self.artifact_uri)
        try:
            with _stop_on_termination():
                if spec.phases.calibrate:
                    self._calibrate(spec, storage)
                # The signal only records the stop while the manager works (a storage call is never cut in half);
                # the loop checks it after each poll.
                with STOP.deferred():
                    finished = manage_landscape(
                        storage,
                        spec,
                        store,
                        self.fingerprint,
                        self.poll_seconds,
                        self.on_event,
                        should_stop=lambda: STOP.requested,
                        on_phase_complete=self.on_phase_complete,
                    )
                if STOP.requested:
                    raise STOP.error()
                return finished
        except WorkerStopped as stopped:
            self.emit(JobStopped("manager", stopped.reason))
            exit_at_once(stopped.exit_code)  # it holds nothing; the manager lock goes with the process

    def _calibrate(self, spec: LandscapeSpec, storage: Any) -> None:
        from gcrl_hpo.orchestration.calibration import calibrate

        def progress(step: int, total: int, success: float) -> None:
            if self.on_event is not None:
                self.on_event(CalibrationProgress(step, total, success))

        calibrate(self.execution.over(Execution.of(spec)).apply(spec), storage, progress)

    def emit(self, event: Event) -> None:
        if self.on_event is not None:
            self.on_event(event)

    def checkpoint(self, *args: Any, **kwargs: Any) -> DelayedSubmission:
        """Requeue as is: the storage says where the work stands."""
        return DelayedSubmission(dataclasses.replace(self))
