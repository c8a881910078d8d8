"""What the orchestration reports while it works: one frozen dataclass per kind of progress event.

The runner, the worker, the tuner and the SLURM jobs call an ``on_event(event)`` callback with these; the CLI renders
them (``match event: case TrialsClaimed(): …``), and nothing in the library prints. Trials are named by their trial
numbers within the phase study.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = [
    "CalibrationProgress",
    "Event",
    "EventCallback",
    "JobRequeued",
    "JobStarted",
    "JobStopped",
    "PhaseOpened",
    "PhaseStatus",
    "SnapshotRefused",
    "SnapshotWritten",
    "StatusChanged",
    "TrainingProgress",
    "TrialResumed",
    "TrialsClaimed",
    "TrialsCompleted",
    "TrialsProposed",
    "TrialsReleased",
]


@dataclass(frozen=True)
class PhaseStatus:
    """Where the open phase stands: trial counts by state, configurations done, and the measured speed."""

    phase: int
    complete: int
    running: int
    waiting: int
    failed: int
    configs_done: int
    design_size: int
    member_steps_per_s: float | None
    eta_seconds: float | None


@dataclass(frozen=True)
class StatusChanged:
    """The open phase's status (after each manager pass); ``finished`` once the whole landscape is complete."""

    status: PhaseStatus
    finished: bool


@dataclass(frozen=True)
class CalibrationProgress:
    """The calibration run reached ``step`` of ``total`` with ``success`` at its last evaluation."""

    step: int
    total: int
    success: float


@dataclass(frozen=True)
class TrialsClaimed:
    """This worker claimed ``trials`` of ``phase`` and trains them."""

    phase: int
    trials: list[int]


@dataclass(frozen=True)
class TrialsCompleted:
    """This worker stored the results of ``trials``."""

    phase: int
    trials: list[int]


@dataclass(frozen=True)
class TrialsReleased:
    """This worker gave ``trials`` back to the queue (stopped, or failed), for ``reason``."""

    phase: int
    trials: list[int]
    reason: str


@dataclass(frozen=True)
class TrialsProposed:
    """The tuner's sampler proposed ``trials`` (now RUNNING for this tuner)."""

    phase: int
    trials: list[int]


@dataclass(frozen=True)
class PhaseOpened:
    """The tuner moved on to ``phase``."""

    phase: int


@dataclass(frozen=True)
class TrialResumed:
    """``trial`` continues from the snapshot at ``step`` written by trial ``trial_number`` (its ``artifact_id``)."""

    phase: int
    trial: int
    trial_number: int
    step: int
    artifact_id: str


@dataclass(frozen=True)
class SnapshotWritten:
    """The training state of ``trials`` at ``step`` was uploaded (``bytes`` in all, taking ``seconds``)."""

    phase: int
    step: int
    trials: list[int]
    bytes: int
    seconds: float


@dataclass(frozen=True)
class SnapshotRefused:
    """``trial``'s stored snapshot could not be used (``reason``): it trains from the phase's start."""

    phase: int
    trial: int
    reason: str


@dataclass(frozen=True)
class TrainingProgress:
    """A batch of ``members`` members of ``phase`` is at step ``done`` of ``total``."""

    phase: int
    done: int
    total: int
    members: int


@dataclass(frozen=True)
class JobStarted:
    """A submitted job (``role`` ``manager`` or ``worker``) started on ``landscape`` as process ``pid``."""

    role: str
    landscape: str
    pid: int


@dataclass(frozen=True)
class JobStopped:
    """A worker job was stopped (``reason``: SIGTERM or SIGHUP) and released its trials. gcrl-hpo does not requeue
    it; SLURM does when the stop was its own ``scontrol requeue`` (a ``scancel`` ends the job)."""

    role: str
    reason: str


@dataclass(frozen=True)
class JobRequeued:
    """A worker job is stopping (``reason``): its trials go back to the queue and submitit requeues the job."""

    role: str
    reason: str


Event = (
    StatusChanged
    | CalibrationProgress
    | TrialsClaimed
    | TrialsCompleted
    | TrialsReleased
    | TrialsProposed
    | PhaseOpened
    | TrialResumed
    | SnapshotWritten
    | SnapshotRefused
    | TrainingProgress
    | JobStarted
    | JobStopped
    | JobRequeued
)
#: The callback every long-running orchestration function takes as ``on_event``.
EventCallback = Callable[[Event], None]
