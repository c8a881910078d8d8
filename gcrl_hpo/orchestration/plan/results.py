"""The result model of ``gcrl-hpo plan``: the measured rates and costs, one phase's projection, and the whole plan.

:class:`TrainingRate`, :class:`MemoryEstimate`, :class:`EvaluationRate`, :class:`DiagnosticsCost` and
:class:`CheckpointCost` hold what was measured (:class:`EvaluationRate` also turns its measured costs into the wall
seconds of a batch of any size); :class:`PhasePlan` holds one phase's projected wall times and :class:`LandscapePlan`
the whole plan, its totals, its summary rows and its JSON form.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from gcrl_hpo.orchestration.plan.formatting import format_bytes, format_seconds, structure_text

__all__ = [
    "CheckpointCost",
    "DiagnosticsCost",
    "EvaluationRate",
    "LandscapePlan",
    "MemoryEstimate",
    "PhasePlan",
    "TrainingRate",
]


@dataclass(frozen=True)
class TrainingRate:
    """Real update steps of ``members`` members: ``steps`` timed steps took ``seconds`` (after ``warmup_seconds``)."""

    members: int
    steps: int
    seconds: float
    compiled: bool
    warmup_seconds: float
    member_chunk: int

    @property
    def member_steps_per_s(self) -> float:
        return self.members * self.steps / self.seconds

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "member_steps_per_s": self.member_steps_per_s}


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes one member and one worker batch need, and the largest members_per_worker that fits.

    ``method`` says how the step's memory was obtained (CUDA peak, or tracked tensor allocations). The training peak of
    M members is ``train_fixed_bytes + M · train_bytes_per_member``; the diagnostics peak ``diagnostics_fixed_bytes +
    M · diagnostics_bytes_per_member``; the worker needs the larger, plus, on a CPU device, the dataset arrays
    (``dataset_host_bytes``) and its evaluation envs (``eval_env_host_bytes`` for the worker batch's lanes), which
    share its RAM. ``max_members_per_worker_whole`` rounds down to whole configurations (a multiple of seeds).
    """

    method: str
    params_per_member: int
    target_per_member: int
    state_bytes_per_member: int
    step_bytes_one_member: int
    step_bytes_measured: int
    measured_members: int
    dataset_device_bytes: int
    dataset_host_bytes: int
    eval_env_host_bytes: int
    train_fixed_bytes: int
    train_bytes_per_member: int
    diagnostics_fixed_bytes: int
    diagnostics_bytes_per_member: int
    one_member_bytes: int
    worker_members: int
    worker_bytes: int
    worker_measured: bool
    device_memory_bytes: int | None
    device_memory_source: str
    max_members_per_worker: int | None
    max_members_per_worker_whole: int | None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EvaluationRate:
    """The evaluation env's cost on this machine, and env steps/s for a batch of m members.

    :mod:`gcrl_hpo.orchestration.plan` describes the measurement and how a batch's rounds are rebuilt from it.

    Attributes:
        episode_steps: T, the time limit each episode is counted to (the spec's ``max_episode_steps`` or the env's).
        episodes_per_member: 5 tasks × ``episodes_per_task``.
        max_envs: the evaluator's lane cap for this env.
        overlap: whether the evaluator overlaps policy calls with env steps on this machine.
        env_seconds_per_step / env_seconds_per_episode: one lane step; one reset (plus the first distance).
        policy_seconds_fixed / policy_seconds_per_member: one batched policy call of U members: c0 + c1·U.
        setup_seconds_per_lane: building one env instance (once per worker and lane).
        measured: what was run: members, lanes, env steps, seconds.
    """

    episode_steps: int
    episodes_per_member: int
    max_envs: int
    overlap: bool
    env_seconds_per_step: float
    env_seconds_per_episode: float
    policy_seconds_fixed: float
    policy_seconds_per_member: float
    setup_seconds_per_lane: float
    measured: dict[str, Any] = field(default_factory=dict)

    def lanes(self, members: int) -> int:
        return min(members * self.episodes_per_member, self.max_envs)

    def seconds(self, members: int) -> float:
        """Wall seconds to evaluate ``members`` members, every episode to its time limit."""
        if members <= 0:
            return 0.0
        episodes = members * self.episodes_per_member
        steps = episodes * self.episode_steps
        lanes = self.lanes(members)
        rounds = steps / lanes
        overlap = self.overlap and episodes >= 2 and lanes >= 2

        def policy(u: int) -> float:
            return self.policy_seconds_fixed + self.policy_seconds_per_member * u

        if overlap:
            half = 0.5 * lanes * self.env_seconds_per_step
            round_seconds = 2 * max(half, policy(math.ceil(members / 2)))
        else:
            round_seconds = lanes * self.env_seconds_per_step + policy(members)
        return rounds * round_seconds + episodes * self.env_seconds_per_episode

    def env_steps_per_s(self, members: int) -> float:
        """Env steps/s of a batch of ``members`` members (policy calls and resets included)."""
        return members * self.episodes_per_member * self.episode_steps / self.seconds(members)

    def setup_seconds(self, members: int) -> float:
        return self.lanes(members) * self.setup_seconds_per_lane

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class DiagnosticsCost:
    """Extraction diagnostics of one phase job: ``build_seconds`` + m · ``seconds_per_member``."""

    pairs: int
    build_seconds: float
    seconds_per_member_pair: float
    measured: dict[str, Any] = field(default_factory=dict)

    @property
    def seconds_per_member(self) -> float:
        return self.pairs * self.seconds_per_member_pair

    def seconds(self, members: int) -> float:
        return self.build_seconds + members * self.seconds_per_member if members > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "seconds_per_member": self.seconds_per_member}


@dataclass(frozen=True)
class CheckpointCost:
    """Serialising one member's checkpoint (safetensors bytes with its sha256); upload time is not included."""

    bytes_per_member: int
    seconds_per_member: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PhasePlan:
    """One phase's projection (``phase`` 0 is a calibrated spec's calibration run).

    ``batches`` lists the member count of every worker batch in claim order; times are wall seconds with the plan's
    workers (rounds of ``workers`` batches, each round as long as its largest batch).
    """

    phase: int
    start_step: int
    end_step: int
    members: int
    batches: tuple[int, ...]
    rounds: int
    train_seconds: float
    eval_seconds: float
    diagnostics_seconds: float
    checkpoint_seconds: float

    @property
    def steps(self) -> int:
        return self.end_step - self.start_step

    @property
    def member_steps(self) -> int:
        return self.members * self.steps

    @property
    def seconds(self) -> float:
        return self.train_seconds + self.eval_seconds + self.diagnostics_seconds + self.checkpoint_seconds

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["batches"] = list(self.batches)
        out.update(steps=self.steps, member_steps=self.member_steps, seconds=self.seconds)
        return out


@dataclass(frozen=True)
class LandscapePlan:
    """The measured rates and the projection of one landscape on one device with ``workers`` workers."""

    name: str
    agent: str
    dataset: str
    device: str
    device_name: str
    workers: int
    seeds: int
    design_size: int
    members_per_worker: int
    batch_members: int
    synthetic_data: bool
    calibrated: bool
    training: TrainingRate
    memory: MemoryEstimate
    evaluation: EvaluationRate
    diagnostics: DiagnosticsCost
    checkpoint: CheckpointCost
    phases: tuple[PhasePlan, ...]
    calibration: PhasePlan | None
    eval_setup_seconds: float
    compile_seconds: float
    measure_seconds: float
    notes: tuple[str, ...] = ()
    #: ``((axis, value), ...)`` of the costliest structure measured (:func:`costliest_config`); empty without
    #: structural axes.
    structure: tuple[tuple[str, int], ...] = ()
    #: Seconds before the first claim: worker processes starting (imports, loading the data), counted once (they
    #: start together); 0 for one in-process worker.
    startup_seconds: float = 0.0
    #: Local CPU workers beside other work: the busy cores measured (other work) and how many times longer each
    #: worker's work takes than measured (:mod:`gcrl_hpo.orchestration.plan.contention`); 1 elsewhere.
    background_cpus: float = 0.0
    cpu_slowdown: float = 1.0

    # -- derived ------------------------------------------------------------------------------------------------------

    @property
    def members_per_phase(self) -> int:
        return self.design_size * self.seeds

    @property
    def batches_per_phase(self) -> int:
        return len(self.phases[0].batches) if self.phases else 0

    @property
    def rounds_per_phase(self) -> int:
        return self.phases[0].rounds if self.phases else 0

    @property
    def eval_rates(self) -> dict[int, float]:
        """Env steps/s per batch size (members) the projection uses."""
        sizes = {m for p in self.phases for m in p.batches}
        if self.calibration is not None:
            sizes.update(self.calibration.batches)
        return {m: self.evaluation.env_steps_per_s(m) for m in sorted(sizes)}

    def _all_phases(self) -> list[PhasePlan]:
        return ([self.calibration] if self.calibration is not None else []) + list(self.phases)

    @property
    def train_seconds(self) -> float:
        return sum(p.train_seconds for p in self._all_phases()) + self.compile_seconds

    @property
    def eval_seconds(self) -> float:
        return sum(p.eval_seconds for p in self._all_phases()) + self.eval_setup_seconds

    @property
    def diagnostics_seconds(self) -> float:
        return sum(p.diagnostics_seconds for p in self._all_phases())

    @property
    def checkpoint_seconds(self) -> float:
        return sum(p.checkpoint_seconds for p in self._all_phases())

    @property
    def total_seconds(self) -> float:
        parts = self.train_seconds + self.eval_seconds + self.diagnostics_seconds + self.checkpoint_seconds
        return self.startup_seconds + parts

    @property
    def member_steps(self) -> int:
        return sum(p.member_steps for p in self._all_phases())

    @property
    def gpu_hours(self) -> float | None:
        """workers × wall hours, on a GPU device (``None`` elsewhere)."""
        return self.workers * self.total_seconds / 3600 if self.device.startswith("cuda") else None

    @property
    def checkpoint_bytes_per_phase(self) -> int:
        return self.members_per_phase * self.checkpoint.bytes_per_member

    # -- output -------------------------------------------------------------------------------------------------------

    def rows(self) -> list[tuple[str, str]]:
        """``(label, value)`` lines summarising the plan, in reading order (the CLI's tables hold the same)."""
        return [*self._measured_rows(), *self._memory_rows(), *self._phase_rows()]

    def _measured_rows(self) -> list[tuple[str, str]]:
        """The landscape, the device and what was measured on it: a step's speed and the evaluation's."""
        t, ev, batch = self.training, self.evaluation, self.batch_members
        structure = f"{structure_text(self.structure)} (measured; cheaper ones cost less)" if self.structure else None
        return [
            ("landscape", f"{self.name}: {self.agent} on {self.dataset}"),
            ("device", f"{self.device} ({self.device_name})"),
            *([("costliest structure", structure)] if structure else []),
            (
                "training",
                f"{t.member_steps_per_s:,.1f} member-steps/s measured at M = {t.members} "
                f"({t.steps} {'compiled' if t.compiled else 'eager'} steps in {t.seconds:.2f} s), scaled per member",
            ),
            (
                "evaluation",
                f"{ev.env_steps_per_s(batch):,.0f} env steps/s for a batch of {batch} "
                f"({ev.lanes(batch)} lanes, episodes of {ev.episode_steps} steps)",
            ),
        ]

    def _memory_rows(self) -> list[tuple[str, str]]:
        """Memory per member and per worker batch, the largest batch that fits, and the batches per phase."""
        mem, batch = self.memory, self.batch_members
        largest = (
            "unknown"
            if mem.max_members_per_worker is None
            else f"{mem.max_members_per_worker:,} (whole configurations: {mem.max_members_per_worker_whole:,}) in "
            f"{format_bytes(mem.device_memory_bytes)} {mem.device_memory_source}"
        )
        members = f"{self.members_per_phase:,} ({self.design_size} configurations × {self.seeds} seeds)"
        return [
            ("memory: one member", f"{format_bytes(mem.one_member_bytes)} (state + one step; {mem.method})"),
            (
                "memory: worker batch",
                f"{format_bytes(mem.worker_bytes)} for {mem.worker_members} members"
                + ("" if mem.worker_measured else " (extrapolated)"),
            ),
            ("largest members_per_worker", largest),
            ("members per phase", members),
            (
                "worker batches per phase",
                f"{self.batches_per_phase} of ≤ {batch} members; {self.rounds_per_phase} rounds with "
                f"{self.workers} worker(s)",
            ),
        ]

    def _phase_rows(self) -> list[tuple[str, str]]:
        """Each phase's time (calibration first), the total and, where known, the GPU-hours."""
        rows = []
        for p in self._all_phases():
            label = "calibration" if p.phase == 0 else f"phase {p.phase}"
            rows.append(
                (
                    label,
                    f"steps {p.start_step:,}→{p.end_step:,}: {format_seconds(p.seconds)} (training "
                    f"{format_seconds(p.train_seconds)}, evaluation {format_seconds(p.eval_seconds)}, diagnostics "
                    f"{format_seconds(p.diagnostics_seconds)}, checkpoints {format_seconds(p.checkpoint_seconds)})",
                )
            )
        startup = f", worker start-up {format_seconds(self.startup_seconds)}" if self.startup_seconds else ""
        rows.append(
            (
                "total",
                f"{format_seconds(self.total_seconds)} (training {format_seconds(self.train_seconds)}, evaluation "
                f"{format_seconds(self.eval_seconds)}{startup}); {self.member_steps:,} member-steps",
            )
        )
        if self.gpu_hours is not None:
            rows.append(("GPU-hours", f"{self.gpu_hours:,.1f}"))
        return rows

    def to_dict(self) -> dict[str, Any]:
        structure = {"structure": dict(self.structure)} if self.structure else {}
        return {
            "name": self.name,
            "agent": self.agent,
            "dataset": self.dataset,
            "device": self.device,
            "device_name": self.device_name,
            "workers": self.workers,
            "seeds": self.seeds,
            "design_size": self.design_size,
            "members_per_worker": self.members_per_worker,
            "batch_members": self.batch_members,
            "members_per_phase": self.members_per_phase,
            "batches_per_phase": self.batches_per_phase,
            "rounds_per_phase": self.rounds_per_phase,
            "synthetic_data": self.synthetic_data,
            "calibrated": self.calibrated,
            "training": self.training.to_dict(),
            "memory": self.memory.to_dict(),
            "evaluation": {
                **self.evaluation.to_dict(),
                "env_steps_per_s": {str(m): r for m, r in self.eval_rates.items()},
            },
            "diagnostics": self.diagnostics.to_dict(),
            "checkpoint": {**self.checkpoint.to_dict(), "bytes_per_phase": self.checkpoint_bytes_per_phase},
            "phases": [p.to_dict() for p in self.phases],
            "calibration": self.calibration.to_dict() if self.calibration is not None else None,
            "eval_setup_seconds": self.eval_setup_seconds,
            "compile_seconds": self.compile_seconds,
            "total": {
                "seconds": self.total_seconds,
                "train_seconds": self.train_seconds,
                "eval_seconds": self.eval_seconds,
                "diagnostics_seconds": self.diagnostics_seconds,
                "checkpoint_seconds": self.checkpoint_seconds,
                "startup_seconds": self.startup_seconds,
                "background_cpus": self.background_cpus,
                "cpu_slowdown": self.cpu_slowdown,
                "member_steps": self.member_steps,
                "gpu_hours": self.gpu_hours,
            },
            "measure_seconds": self.measure_seconds,
            "notes": list(self.notes),
            **structure,
        }
