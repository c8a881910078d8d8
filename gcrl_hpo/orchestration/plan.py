"""Know the cost first: what a landscape will take on this machine, measured before it runs (``gcrl-hpo plan``).

:func:`plan_landscape` measures, in well under a minute on the spec's device (or the one given), the pieces a
landscape's wall time and memory are made of, and projects them onto the spec's phases, worker batches and N workers.
It writes nothing: no storage is opened, no artifact, no file.

Measured (each on the real code path a worker runs)
---------------------------------------------------
- **training**: member-steps/s of :meth:`MemberTrainer.step <gcrl_hpo.training.train.MemberTrainer.step>` for the spec's
  agent
  at M = min(worker batch, cap) members (cap: 8 on a CPU, the worker batch itself on CUDA), after one warm-up step;
  with ``compile`` the compiled step, its warm-up (the compilation) reported apart and counted once per worker (the
  compiled code is cached across a worker's phase jobs). A batch of m members then trains ``steps × m / rate`` s: the
  rate measured at M is scaled **per member**.
- **memory**: on CUDA the ``torch.cuda.max_memory_allocated`` peak over the timed steps (peak statistics reset first),
  at M = 1 and at the measured M; elsewhere an accounting: the training state from the flat ``[M, P]`` tensors
  (parameters, target, both Adam moments, counters), the dataset arrays, and the tensors one eager step allocates
  (activations, gradients, the batch), **measured** by tracking every tensor the step's operators allocate and free
  (a ``TorchDispatchMode``; numpy index arrays and the allocator's caching are not counted), at M = 1 and at the
  measured M. A worker batch beyond the measured M is extrapolated as ``A·min(M, chunk) + G·M`` (member chunks bound
  the activations on a CPU; see :data:`gcrl_hpo.training.train.CPU_CHUNK_ELEMENTS`). The diagnostics afterwards need ``M
  ×
  pairs`` float32 advantages; the evaluation environments live in host RAM (the RSS growth while building them).
- **evaluation**: a :class:`~gcrl_hpo.evaluation.RolloutEvaluator` (in-process, as a worker builds it) runs short
  rollouts of freshly initialised members twice (two episode lengths, two member counts, policy inference not
  overlapped, so env time and policy time come apart): env seconds per step and per episode (reset), and the batched
  policy call as ``c0 + c1·U`` for U members. With the live episodes per member of the real batch, the projection
  rebuilds the evaluator's rounds: L lanes (``min(episodes, max_envs)``), each round steps every lane and makes one
  policy call over every member with unfinished episodes; with overlap (≥ 2 CPUs, the evaluator's default) the two
  halves' policy calls hide behind the other half's env steps. That gives the env steps/s of each batch size, and
  evaluation = members × episodes_per_task × 5 tasks × episode length / env steps/s, an upper bound (every episode is
  counted to its time limit; a successful one ends earlier). Building the lanes is a one-off per worker.
- **diagnostics**: :func:`~gcrl_hpo.training.diagnostics.compute_diagnostics` on a reduced probe (one batch of 32
  anchors with
  the spec's negatives), scaled per member and per (anchor, goal) pair to the spec's probe, plus building that probe
  (once per phase job); **checkpoints**: serialising one member (bytes and seconds, per member).

Projection
----------
A phase trains ``end − start`` steps (phase 1 from step 0; a calibrated spec: ``max_steps`` split into ``count``
equal phases, the longest the calibration can give, plus the calibration run itself: ``seeds`` members to
``max_steps`` with an evaluation at every step of its grid). Its ``design × seeds`` members are claimed in batches of
⌊members_per_worker / seeds⌋ whole configurations (``ceil(design / that)`` batches, the last one possibly smaller);
with N workers the batches run in ``ceil(batches / N)`` rounds, a round as long as its largest batch, phases one after
another. The total adds the one-offs (building the evaluation envs, compilation) once.

Structural axes
---------------
A d-dimensional landscape's per-member axes (η, α, :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS`) change no
cost. Its structural axes (:data:`~gcrl_hpo.landscape.axes.STRUCTURAL_FIELDS`: network widths, batch size, latent
size) do, and only configurations of one structure share a worker batch. Every measurement is then made on the
**costliest structure** (:func:`costliest_config`: each structural axis at its largest value in the design, or at its
upper bound for a tuning study), so the times and the memory are upper bounds for every cheaper structure, and the
phase's batches replay the workers' claims over the design (:func:`structure_batches`). The plan says so.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.names import DatasetName
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.axes import STRUCTURAL_FIELDS, apply_point, structure_key
from gcrl_hpo.landscape.phases import split_phases
from gcrl_hpo.landscape.spec import OGBENCH_TASKS, LandscapeSpec

__all__ = [
    "CPU_MEASURE_MEMBERS",
    "SYNTHETIC_STATES",
    "CheckpointCost",
    "DiagnosticsCost",
    "EvaluationRate",
    "LandscapePlan",
    "MeasurementCache",
    "MemoryEstimate",
    "PhasePlan",
    "PlanError",
    "TrainingRate",
    "batch_sizes",
    "costliest_config",
    "dataset_files_missing",
    "format_bytes",
    "format_seconds",
    "plan_landscape",
    "project_phase",
    "structure_batches",
    "synthetic_goal_dataset",
]

#: Members measured at most on a CPU (the rate is scaled per member to the worker batch).
CPU_MEASURE_MEMBERS = 8
#: States of a synthetic training dataset (OGBench's standard datasets hold 1M states), of episodes of this length.
SYNTHETIC_STATES = 1_000_000
SYNTHETIC_EPISODE_STATES = 1001
#: Lanes (env instances) the evaluation measurement builds at most: manipulation envs take ~0.8 s each to build.
EVAL_MEASURE_LANES = {"maze": 16, "manipulation": 4}
#: Env steps of the longer evaluation measurement run.
EVAL_MEASURE_STEPS = 800
#: Anchors of the reduced diagnostics probe, and members it is measured with.
DIAGNOSTICS_MEASURE_ANCHORS = 32
DIAGNOSTICS_MEASURE_MEMBERS = 2

Progress = Callable[[str], None]


class PlanError(GcrlHpoError):
    """A plan cannot be made as asked (a device this machine lacks, a bad worker count)."""


# ---------------------------------------------------------------------------------------------------------------------
# Results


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
    """The evaluation env's cost on this machine, and env steps/s for a batch of m members (see the module doc).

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
        return self.train_seconds + self.eval_seconds + self.diagnostics_seconds + self.checkpoint_seconds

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
        t, mem, ev = self.training, self.memory, self.evaluation
        batch = self.batch_members
        rows = [
            ("landscape", f"{self.name}: {self.agent} on {self.dataset}"),
            ("device", f"{self.device} ({self.device_name})"),
            *(
                [("costliest structure", f"{_structure_text(self.structure)} (measured; cheaper ones cost less)")]
                if self.structure
                else []
            ),
            (
                "training",
                f"{t.member_steps_per_s:,.1f} member-steps/s measured at M = {t.members} "
                f"({t.steps} {'compiled' if t.compiled else 'eager'} steps in {t.seconds:.2f} s), scaled per member",
            ),
            (
                "evaluation",
                f"{self.evaluation.env_steps_per_s(batch):,.0f} env steps/s for a batch of {batch} "
                f"({ev.lanes(batch)} lanes, episodes of {ev.episode_steps} steps)",
            ),
            ("memory: one member", f"{format_bytes(mem.one_member_bytes)} (state + one step; {mem.method})"),
            (
                "memory: worker batch",
                f"{format_bytes(mem.worker_bytes)} for {mem.worker_members} members"
                + ("" if mem.worker_measured else " (extrapolated)"),
            ),
            (
                "largest members_per_worker",
                "unknown"
                if mem.max_members_per_worker is None
                else f"{mem.max_members_per_worker:,} "
                f"(whole configurations: {mem.max_members_per_worker_whole:,}) in "
                f"{format_bytes(mem.device_memory_bytes)} {mem.device_memory_source}",
            ),
            (
                "members per phase",
                f"{self.members_per_phase:,} ({self.design_size} configurations × {self.seeds} seeds)",
            ),
            (
                "worker batches per phase",
                f"{self.batches_per_phase} of ≤ {batch} members; {self.rounds_per_phase} rounds with "
                f"{self.workers} worker(s)",
            ),
        ]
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
        rows.append(
            (
                "total",
                f"{format_seconds(self.total_seconds)} (training {format_seconds(self.train_seconds)}, evaluation "
                f"{format_seconds(self.eval_seconds)}); {self.member_steps:,} member-steps",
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
                "member_steps": self.member_steps,
                "gpu_hours": self.gpu_hours,
            },
            "measure_seconds": self.measure_seconds,
            "notes": list(self.notes),
            **structure,
        }


def _structure_text(structure: Any) -> str:
    return ", ".join(f"{name} = {value:,}" for name, value in dict(structure).items())


def format_seconds(seconds: float | None) -> str:
    """A duration for people: ``4.2 s``, ``12.5 min``, ``3.1 h``, ``2.4 d``, ``1.3 y``."""
    if seconds is None or not math.isfinite(seconds):
        return "–"
    for unit, size in (("y", 365 * 86400), ("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size * (2 if unit == "min" else 1):
            return f"{seconds / size:,.1f} {unit}"
    return f"{seconds:.1f} s"


def format_bytes(count: float | None) -> str:
    if count is None:
        return "–"
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if count >= size:
            return f"{count / size:,.1f} {unit}"
    return f"{int(count)} B"


# ---------------------------------------------------------------------------------------------------------------------
# Projection: pure arithmetic over the measured costs


def batch_sizes(design_size: int, seeds: int, members_per_worker: int) -> list[int]:
    """Member counts of a phase's worker batches in claim order: whole configurations, ⌊mpw / seeds⌋ per batch."""
    per_claim = max(1, members_per_worker // seeds)
    full, rest = divmod(design_size, per_claim)
    return [per_claim * seeds] * full + ([rest * seeds] if rest else [])


def _structural_axes(spec: LandscapeSpec) -> list[str]:
    return [name for name in spec.search_space.names if name in STRUCTURAL_FIELDS]


def costliest_config(spec: LandscapeSpec) -> tuple[AgentConfig, dict[str, int]]:
    """The configuration of the landscape's costliest batch, and its structural axes' values (``{}`` without any).

    Every structural axis (widths, batch size, latent size) costs more time and memory the larger it is, so each is
    taken at its largest value among the design's points (a tuning study has no design: at its search space's upper
    bound); per-member axes stay at the base configuration's values, they change no cost. Without a structural axis
    this is the spec's agent config."""
    base = spec.agent_config()
    names = _structural_axes(spec)
    if not names:
        return base, {}
    if spec.tuning is None:
        from gcrl_hpo.landscape.design import landscape_design

        design = landscape_design(spec)
        values = {name: max(int(point.values[name]) for point in design) for name in names}
    else:
        dims = spec.search_space.dimensions()
        values = {name: int(dims[name].high) for name in names}
    return apply_point(base, values), values


def structure_batches(spec: LandscapeSpec) -> list[int]:
    """Member counts of a phase's worker batches in claim order.

    A worker claims WAITING trials in trial-number (design) order: the first one and the next ones of its network
    structure, up to ⌊members_per_worker / seeds⌋ configurations. Without structural axes that is
    :func:`batch_sizes`; a tuning study's proposals are unknown beforehand, so it gets :func:`batch_sizes` too."""
    mpw, seeds = spec.worker.members_per_worker, spec.seeds
    if not _structural_axes(spec) or spec.tuning is not None:
        return batch_sizes(spec.design.size, seeds, mpw)
    from gcrl_hpo.landscape.design import landscape_design

    base = spec.agent_config()
    keys = [structure_key(apply_point(base, point.values)) for point in landscape_design(spec)]
    per_claim = max(1, mpw // seeds)
    waiting = list(range(len(keys)))
    sizes = []
    while waiting:
        claim = [i for i in waiting if keys[i] == keys[waiting[0]]][:per_claim]
        sizes.append(len(claim) * seeds)
        taken = set(claim)
        waiting = [i for i in waiting if i not in taken]
    return sizes


def project_phase(
    phase: int,
    start_step: int,
    end_step: int,
    batches: list[int],
    workers: int,
    member_steps_per_s: float,
    eval_seconds: Callable[[int], float],
    diagnostics_seconds: Callable[[int], float],
    checkpoint_seconds_per_member: float,
) -> PhasePlan:
    """One phase's wall times: batches in rounds of ``workers``, each round as long as its largest batch."""
    steps = end_step - start_step
    rounds = [batches[i : i + workers] for i in range(0, len(batches), workers)]

    def wall(cost: Callable[[int], float]) -> float:
        return sum(max(cost(m) for m in group) for group in rounds)

    return PhasePlan(
        phase=phase,
        start_step=start_step,
        end_step=end_step,
        members=sum(batches),
        batches=tuple(batches),
        rounds=len(rounds),
        train_seconds=wall(lambda m: m * steps / member_steps_per_s),
        eval_seconds=wall(eval_seconds),
        diagnostics_seconds=wall(diagnostics_seconds),
        checkpoint_seconds=wall(lambda m: m * checkpoint_seconds_per_member),
    )


# ---------------------------------------------------------------------------------------------------------------------
# Data


def dataset_files_missing(spec: LandscapeSpec) -> list[Path]:
    """The spec's dataset files (``NAME.npz``, ``NAME-val.npz``) that are not in its dataset folder."""
    from gcrl_hpo.data.loading import resolve_dataset_dir
    from gcrl_hpo.data.writer import dataset_paths

    return [p for p in dataset_paths(resolve_dataset_dir(spec.dataset_dir), spec.dataset) if not p.exists()]


def synthetic_goal_dataset(
    obs_dim: int, action_dim: int, states: int = SYNTHETIC_STATES, episode_states: int = SYNTHETIC_EPISODE_STATES
) -> GoalDataset:
    """Random observations and actions in OGBench's compact layout (episodes of ``episode_states`` states).

    Training cost does not depend on the values, only on the sizes (and the table size on the sampler's gathers)."""
    episode_states = max(2, min(episode_states, states))
    episodes = max(1, states // episode_states)
    n = episodes * episode_states
    rng = np.random.default_rng(0)
    last = np.zeros(n, np.float32)
    last[episode_states - 1 :: episode_states] = 1
    terminals = np.minimum(last + np.concatenate([last[1:], [1.0]]), 1).astype(np.float32)
    return GoalDataset(
        rng.standard_normal((n, obs_dim), dtype=np.float32),
        rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
        terminals,
        1 - last,
        source="synthetic",
    )


def _dataset_bytes(dataset: GoalDataset) -> int:
    arrays = (
        dataset.observations,
        dataset.actions,
        dataset.terminals,
        dataset.valids,
        dataset.valid_indices,
        dataset.trajectory_end,
    )
    return int(sum(a.nbytes for a in arrays))


# ---------------------------------------------------------------------------------------------------------------------
# Measurements


class _TensorPeak:
    """Peak bytes of the tensors allocated (and not yet freed) while active, by every operator dispatched.

    Outputs that alias an input (views, in-place ops) and storages seen before are not counted again; a storage's
    bytes are released when its last reference dies (weak references to the storage objects)."""

    def __init__(self) -> None:
        from torch.utils._python_dispatch import TorchDispatchMode
        from torch.utils._pytree import tree_leaves

        tracker = self

        class Mode(TorchDispatchMode):
            def __torch_dispatch__(self, func, types, args=(), kwargs=None):
                out = func(*args, **(kwargs or {}))
                inputs = {
                    t.untyped_storage().data_ptr() for t in tree_leaves((args, kwargs)) if isinstance(t, torch.Tensor)
                }
                for t in tree_leaves(out):
                    if isinstance(t, torch.Tensor):
                        tracker._allocated(t, inputs)
                return out

        self._mode = Mode()
        self._live: dict[int, int] = {}
        self.current = 0
        self.peak = 0

    def _allocated(self, tensor: torch.Tensor, inputs: set[int]) -> None:
        storage = tensor.untyped_storage()
        key = id(storage)
        if key in self._live or storage.data_ptr() in inputs:
            return
        size = int(storage.nbytes())
        self._live[key] = size
        self.current += size
        self.peak = max(self.peak, self.current)
        weakref.finalize(storage, self._freed, key)

    def _freed(self, key: int) -> None:
        self.current -= self._live.pop(key, 0)

    def __enter__(self) -> _TensorPeak:
        self._mode.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._mode.__exit__(*exc)


def _tracked_step(trainer: Any) -> int:
    """Peak bytes of the tensors one eager :meth:`MemberTrainer.step` allocates."""
    with _TensorPeak() as tracker:
        trainer.step()
    return tracker.peak


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _state_bytes(trainer: Any) -> int:
    state = trainer.state
    tensors = [state.params, state.adam.exp_avg, state.adam.exp_avg_sq, state.adam.count, state.steps]
    tensors.append(state.diverged_at)
    if state.target is not None:
        tensors.append(state.target)
    return int(sum(t.numel() * t.element_size() for t in tensors))


def _members(count: int) -> list[Any]:
    from gcrl_hpo.training.train import Member

    return [Member(init_seed=i, data_seed=i, learning_rate=3e-4, awr_temperature=3.0) for i in range(count)]


@dataclass
class _TrainingMeasurement:
    rate: TrainingRate
    state_bytes_per_member: int
    step_bytes_one: int
    step_bytes_measured: int
    peak_one: int | None  # CUDA: peak above the allocations before the trainer, at M = 1
    peak_measured: int | None
    dataset_device_bytes: int
    chunk_at_batch: int
    checkpoint: CheckpointCost
    method: str


def _measure_training(
    agent: Agent,
    dataset: GoalDataset,
    device: torch.device,
    members: int,
    batch_members: int,
    compile: bool,
    min_steps: int,
    min_seconds: float,
    progress: Progress,
    precision: str = "float32",
) -> _TrainingMeasurement:
    """Time real steps at ``members`` members (halving on a CUDA out-of-memory error) and measure their memory."""
    while True:
        try:
            return _measure_training_at(
                agent, dataset, device, members, batch_members, compile, min_steps, min_seconds, progress, precision
            )
        except torch.cuda.OutOfMemoryError:
            if device.type != "cuda" or members <= 1:
                raise
            torch.cuda.empty_cache()
            progress(f"out of GPU memory at M = {members}; measuring at {members // 2}")
            members //= 2


def _measure_training_at(
    agent: Agent,
    dataset: GoalDataset,
    device: torch.device,
    members: int,
    batch_members: int,
    compile: bool,
    min_steps: int,
    min_seconds: float,
    progress: Progress,
    precision: str = "float32",
) -> _TrainingMeasurement:
    from gcrl_hpo.training.checkpoint import member_checkpoint_bytes
    from gcrl_hpo.training.train import MemberTrainer, member_chunk_size

    cuda = device.type == "cuda"
    mode = "compiled" if compile else "eager"
    progress(f"training: {mode} {precision} update steps of {members} member(s) on {device}")
    base = torch.cuda.memory_allocated(device) if cuda else 0
    trainer = MemberTrainer(agent, dataset, _members(members), device=device, compile=compile, precision=precision)
    dataset_device = 0
    if device.type != "cpu":  # on a CPU the sampler's tables share the dataset's arrays
        tables = [t for t in vars(trainer.sampler).values() if isinstance(t, torch.Tensor)]
        dataset_device = int(sum(t.untyped_storage().nbytes() for t in tables))
    start = time.perf_counter()
    trainer.step()
    _sync(device)
    warmup = time.perf_counter() - start
    step_measured = 0
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
    elif not compile:
        step_measured = _tracked_step(trainer)
    steps, start = 0, time.perf_counter()
    while steps < min_steps or (time.perf_counter() - start < min_seconds and steps < 1000):
        trainer.step()
        steps += 1
    _sync(device)
    seconds = time.perf_counter() - start
    peak_measured = torch.cuda.max_memory_allocated(device) - base if cuda else None
    state_per_member = _state_bytes(trainer) // members
    start = time.perf_counter()
    blob = member_checkpoint_bytes(trainer, 0, extra={"landscape": "plan", "phase": 1, "config_index": 0, "seed": 0})
    checkpoint = CheckpointCost(len(blob), time.perf_counter() - start)
    rate = TrainingRate(members, steps, seconds, compile, warmup, trainer.member_chunk)
    del trainer, blob
    if compile and not cuda:  # the tracker needs eager operators: the same step, uncompiled
        step_measured = _tracked_step(
            MemberTrainer(agent, dataset, _members(members), device=device, precision=precision)
        )
    # One member alone: its CUDA peak, or its tracked step.
    step_one, peak_one = step_measured, peak_measured
    if members > 1:
        if cuda:
            torch.cuda.empty_cache()
            base = torch.cuda.memory_allocated(device)
        one = MemberTrainer(agent, dataset, _members(1), device=device, precision=precision)
        one.step()
        _sync(device)
        if cuda:
            torch.cuda.reset_peak_memory_stats(device)
            one.step()
            _sync(device)
            peak_one = torch.cuda.max_memory_allocated(device) - base
        else:
            step_one = _tracked_step(one)
        del one
    if cuda:
        method = "measured: torch.cuda.max_memory_allocated over real steps (peak statistics reset first)"
    else:
        method = "accounted: training state from the [M, P] tensors + the tensors one eager step allocates (tracked)"
    return _TrainingMeasurement(
        rate=rate,
        state_bytes_per_member=state_per_member,
        step_bytes_one=step_one,
        step_bytes_measured=step_measured,
        peak_one=peak_one,
        peak_measured=peak_measured,
        dataset_device_bytes=dataset_device,
        chunk_at_batch=member_chunk_size("auto", batch_members, device, agent),
        checkpoint=checkpoint,
        method=method,
    )


def _rss_bytes() -> int:
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _available_ram() -> int | None:
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def _measure_evaluation(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    device: torch.device,
    batch_members: int,
    episode_steps: int,
    progress: Progress,
) -> tuple[EvaluationRate, int]:
    """The evaluation costs (see the module docstring) and the host bytes one env lane takes."""
    from gcrl_hpo.evaluation import DEFAULT_MAX_ENVS_MANIPULATION, DEFAULT_MAX_ENVS_MAZE, RolloutEvaluator

    per_member = OGBENCH_TASKS * spec.evaluation.episodes_per_task
    max_envs = DEFAULT_MAX_ENVS_MAZE if name.is_maze else DEFAULT_MAX_ENVS_MANIPULATION
    lanes = min(batch_members * per_member, max_envs)
    live = min(per_member, max(1, round(lanes / min(batch_members, lanes))))  # live episodes per member
    cap = EVAL_MEASURE_LANES["maze" if name.is_maze else "manipulation"]
    # Two member counts (for the policy's c0 + c1·U) within the lane cap: fewer live episodes per member if need be.
    members_a = min(batch_members, max(2, cap // live))
    live = max(1, min(live, cap // members_a))
    tasks = min(OGBENCH_TASKS, live)
    episodes_per_task = max(1, live // tasks)
    live = tasks * episodes_per_task
    members_b = max(1, members_a // 2)
    long_steps = min(episode_steps, max(2, EVAL_MEASURE_STEPS // (members_b * live)))
    short_steps = max(1, long_steps // 2)
    overlap = (os.cpu_count() or 1) >= 2
    threads = max(1, torch.get_num_threads() - 1) if overlap else None
    runs = []
    rss_lane = 0
    for members, steps in ((members_a, short_steps), (members_b, long_steps)):
        progress(f"evaluation: {members} member(s) × {live} episode(s) of {steps} steps on {name.env_name}")
        params = agent.layout.init(range(members), device)
        rss_before = _rss_bytes()
        with RolloutEvaluator(
            name.name,
            max_episode_steps=steps,
            policy_dtype=spec.evaluation.torch_policy_dtype,
            overlap=False,
            policy_threads=threads,
        ) as evaluator:
            result = evaluator.evaluate(
                agent, params, episodes_per_task, spec.evaluation.eval_seed, task_ids=tuple(range(1, tasks + 1))
            )
            if not runs:
                rss_lane = max(0, _rss_bytes() - rss_before) // (members * live)
        runs.append(
            {
                "members": members,
                "episodes": members * live,
                "episode_steps": steps,
                "env_steps": result.env_steps,
                "env_seconds": result.env_seconds,
                "policy_seconds": result.policy_seconds,
                "policy_calls": result.policy_calls,
                "setup_seconds": result.setup_seconds,
            }
        )
    ra, rb = runs
    # env seconds = a · episodes + b · steps, from the two runs (different episode lengths).
    det = ra["episodes"] * rb["env_steps"] - rb["episodes"] * ra["env_steps"]
    per_episode = 0.0
    per_step = (ra["env_seconds"] + rb["env_seconds"]) / max(1, ra["env_steps"] + rb["env_steps"])
    if det != 0:
        a = (ra["env_seconds"] * rb["env_steps"] - rb["env_seconds"] * ra["env_steps"]) / det
        b = (ra["episodes"] * rb["env_seconds"] - rb["episodes"] * ra["env_seconds"]) / det
        if a >= 0 and b > 0:
            per_episode, per_step = a, b
    # seconds per policy call = c0 + c1 · U (U members in the call), from the two member counts.
    pa = ra["policy_seconds"] / max(1, ra["policy_calls"])
    pb = rb["policy_seconds"] / max(1, rb["policy_calls"])
    if members_a != members_b:
        c1 = max(0.0, (pa - pb) / (members_a - members_b))
        c0 = max(0.0, pa - c1 * members_a)
    else:  # one member count: all of it per member (the larger batches then cost more, not less)
        c0, c1 = 0.0, max(pa, pb) / members_a
    rate = EvaluationRate(
        episode_steps=episode_steps,
        episodes_per_member=per_member,
        max_envs=max_envs,
        overlap=overlap,
        env_seconds_per_step=per_step,
        env_seconds_per_episode=per_episode,
        policy_seconds_fixed=c0,
        policy_seconds_per_member=c1,
        setup_seconds_per_lane=(ra["setup_seconds"] + rb["setup_seconds"]) / (ra["episodes"] + rb["episodes"]),
        measured={"runs": runs, "live_episodes_per_member": live, "policy_threads": threads},
    )
    return rate, rss_lane


def _measure_diagnostics(
    spec: LandscapeSpec,
    name: DatasetName,
    agent: Agent,
    val: GoalDataset,
    device: torch.device,
    progress: Progress,
) -> DiagnosticsCost:
    from gcrl_hpo.training.diagnostics import DiagnosticBatches, compute_diagnostics, maze_xy_dims

    probe_spec = spec.diagnostics
    progress(f"diagnostics: probe {probe_spec.batches} × {probe_spec.batch_size} anchors × {probe_spec.negatives}")
    start = time.perf_counter()
    probe = DiagnosticBatches.build(
        val,
        agent.config.sampling,
        batch_size=probe_spec.batch_size,
        num_batches=probe_spec.batches,
        num_negatives=probe_spec.negatives,
        negatives=probe_spec.negative_goals,
        xy_dims=maze_xy_dims(name),
        device=device,
    )
    build_seconds = time.perf_counter() - start
    pairs = probe.num_pairs
    del probe
    small = DiagnosticBatches.build(
        val,
        agent.config.sampling,
        batch_size=min(probe_spec.batch_size, DIAGNOSTICS_MEASURE_ANCHORS),
        num_batches=1,
        num_negatives=probe_spec.negatives,
        negatives=probe_spec.negative_goals,
        xy_dims=maze_xy_dims(name),
        device=device,
    )
    members = DIAGNOSTICS_MEASURE_MEMBERS
    params = agent.layout.init(range(members), device)
    temperatures = torch.full((members,), 3.0, device=device)
    compute_diagnostics(agent, params, small, temperatures, w_max=agent.config.w_max)  # warm-up
    _sync(device)
    start = time.perf_counter()
    compute_diagnostics(agent, params, small, temperatures, w_max=agent.config.w_max)
    _sync(device)
    seconds = time.perf_counter() - start
    return DiagnosticsCost(
        pairs=pairs,
        build_seconds=build_seconds,
        seconds_per_member_pair=seconds / (members * small.num_pairs),
        measured={"members": members, "pairs": small.num_pairs, "seconds": seconds},
    )


# ---------------------------------------------------------------------------------------------------------------------
# The plan


class MeasurementCache:
    """Measurements reused across plans of one process (e.g. the 16 paper landscapes share 4 agents × 4 datasets):
    keyed by what determines them (agent and its config, dims, device, member count, compile; env and policy)."""

    def __init__(self) -> None:
        self.training: dict[str, _TrainingMeasurement] = {}
        self.evaluation: dict[str, tuple[EvaluationRate, int]] = {}
        self.diagnostics: dict[str, DiagnosticsCost] = {}
        self.datasets: dict[tuple[int, int, int], tuple[GoalDataset, GoalDataset]] = {}


def _key(*parts: Any) -> str:
    return json.dumps(parts, sort_keys=True, default=str)


def _check_device(device: str) -> torch.device:
    kind = device.partition(":")[0]
    if kind == "cuda" and not torch.cuda.is_available():
        raise PlanError(
            f"device {device!r} is not available on this machine (torch.cuda.is_available() is False); plan for "
            "this machine's CPU with --device cpu, or run the plan on the GPU machine"
        )
    if kind == "cuda":
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise PlanError(f"device {device!r} does not exist: {torch.cuda.device_count()} CUDA device(s) here")
    if kind == "mps" and not torch.backends.mps.is_available():
        raise PlanError("device 'mps' is not available on this machine; use --device cpu")
    return torch.device(device)


def _device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    if device.type == "cpu":
        return f"{os.cpu_count()} CPU(s), {torch.get_num_threads()} torch thread(s)"
    return device.type


def _env_info(name: DatasetName) -> tuple[int, int, int]:
    """(observation size, action size, time limit) of the dataset's evaluation env."""
    from gcrl_hpo.data.loading import make_env

    env = make_env(name)
    try:
        limit = env.spec.max_episode_steps if env.spec is not None else None
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape)), int(limit or 1000)
    finally:
        env.close()


def plan_landscape(
    spec: LandscapeSpec,
    device: str | None = None,
    workers: int = 1,
    members_per_worker: int | None = None,
    compile: bool | None = None,
    dataset_dir: str | None = None,
    synthetic_data: bool = False,
    measure_steps: int = 3,
    measure_seconds: float = 1.0,
    measure_members: int | None = None,
    synthetic_states: int = SYNTHETIC_STATES,
    on_progress: Progress | None = None,
    cache: MeasurementCache | None = None,
) -> LandscapePlan:
    """Measure what ``spec`` costs on ``device`` and project it (see the module docstring). Writes nothing.

    Args:
        device: where members train (default: the spec's ``device``); must exist on this machine.
        workers: N workers, each with a device like this one (phases are sequential; a phase's batches split over
            the workers).
        members_per_worker: overrides the spec's ``[worker] members_per_worker``.
        compile: overrides the spec's ``[worker] compile``.
        dataset_dir: overrides the spec's ``dataset_dir``.
        synthetic_data: measure on random data of the env's observation/action sizes instead of loading the dataset
            (``synthetic_states`` states). Without it the dataset is loaded (no download): a missing file raises
            :class:`~gcrl_hpo.data.errors.DatasetMissingError` naming it and how to get it.
        measure_steps: at least this many timed update steps (and at least ``measure_seconds`` of them).
        measure_members: members of the timed steps (default: min(worker batch, 8) on a CPU, the worker batch on a
            GPU).
        on_progress: called with a line per measurement.
        cache: reuse measurements across calls (:class:`MeasurementCache`).
    """
    started = time.perf_counter()
    progress = on_progress or (lambda _line: None)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise PlanError(f"workers = {workers!r}: must be a positive integer")
    if isinstance(measure_steps, bool) or not isinstance(measure_steps, int) or measure_steps < 1:
        raise PlanError(f"measure_steps = {measure_steps!r}: must be a positive integer")
    changes: dict[str, Any] = {}
    if device is not None:
        changes["device"] = device
    if dataset_dir is not None:
        changes["dataset_dir"] = str(dataset_dir)
    worker_changes: dict[str, Any] = {}
    if members_per_worker is not None:
        worker_changes["members_per_worker"] = members_per_worker
    if compile is not None:
        worker_changes["compile"] = bool(compile)
    if worker_changes:
        changes["worker"] = dataclasses.replace(spec.worker, **worker_changes)
    if changes:
        spec = dataclasses.replace(spec, **changes)
    torch_device = _check_device(spec.device)
    cache = cache or MeasurementCache()
    notes: list[str] = []
    name = spec.dataset_name
    available_ram = _available_ram()

    obs_dim, action_dim, env_limit = _env_info(name)
    if synthetic_data:
        key = (obs_dim, action_dim, synthetic_states)
        if key not in cache.datasets:
            progress(f"synthetic data: {synthetic_states:,} states of {obs_dim} / {action_dim} dims")
            cache.datasets[key] = (
                synthetic_goal_dataset(obs_dim, action_dim, synthetic_states),
                synthetic_goal_dataset(obs_dim, action_dim, max(2 * SYNTHETIC_EPISODE_STATES, synthetic_states // 10)),
            )
        train, val = cache.datasets[key]
        notes.append(
            f"synthetic data: update steps measured on random data of {name.env_name}'s sizes (obs {obs_dim}, action "
            f"{action_dim}; {train.num_states:,} training states), not on {spec.dataset}"
        )
    else:
        from gcrl_hpo.data.loading import load_offline_data

        progress(f"loading {spec.dataset}")
        data = load_offline_data(spec.dataset, spec.dataset_dir, download=False)
        train, val = data.train, data.val
    # Structural axes: measure the costliest structure (an upper bound for the others); batches hold one structure.
    config, structure = costliest_config(spec)
    agent = make_agent(spec.agent, config, train.obs_dim, train.action_dim)
    sizes = structure_batches(spec)
    batch = max(sizes)  # without structural axes the first batch, a full one
    compiled = spec.worker.compile
    if measure_members is None:
        measure_members = min(batch, CPU_MEASURE_MEMBERS) if torch_device.type != "cuda" else batch
    measure_members = max(1, min(int(measure_members), batch))

    config_key = config.to_dict()
    train_key = _key(spec.agent, config_key, train.obs_dim, train.action_dim, train.num_states, str(torch_device),
                     measure_members, batch, compiled, measure_steps, spec.precision)  # fmt: skip
    if train_key not in cache.training:
        cache.training[train_key] = _measure_training(
            agent,
            train,
            torch_device,
            measure_members,
            batch,
            compiled,
            measure_steps,
            measure_seconds,
            progress,
            spec.precision,
        )
    tm = cache.training[train_key]

    episode_steps = spec.evaluation.max_episode_steps or env_limit
    actor_key = [list(config.actor_hidden), obs_dim, action_dim]
    eval_key = _key(spec.dataset, actor_key, spec.evaluation.to_dict(), episode_steps, batch, str(torch_device))
    if eval_key not in cache.evaluation:
        cache.evaluation[eval_key] = _measure_evaluation(
            spec, name, agent, torch_device, batch, episode_steps, progress
        )
    evaluation, rss_lane = cache.evaluation[eval_key]

    diag_key = _key(spec.agent, config_key, obs_dim, action_dim, val.num_states, spec.diagnostics.to_dict(),
                    str(torch_device), spec.dataset if not synthetic_data else name.family)  # fmt: skip
    if diag_key not in cache.diagnostics:
        cache.diagnostics[diag_key] = _measure_diagnostics(spec, name, agent, val, torch_device, progress)
    diagnostics = cache.diagnostics[diag_key]

    memory = _memory(spec, agent, tm, train, val, evaluation, rss_lane, diagnostics, torch_device, batch, available_ram)

    # -- projection
    per_member_rate = tm.rate.member_steps_per_s
    if spec.phases.calibrate:
        ends = split_phases(spec.phases.max_steps, spec.phases.count)
        calibration_eval = len(spec.phases.eval_steps) * evaluation.seconds(spec.seeds)
        calibration = PhasePlan(
            phase=0,
            start_step=0,
            end_step=spec.phases.max_steps,
            members=spec.seeds,
            batches=(spec.seeds,),
            rounds=1,
            train_seconds=spec.seeds * spec.phases.max_steps / per_member_rate,
            eval_seconds=calibration_eval,
            diagnostics_seconds=0.0,
            checkpoint_seconds=0.0,
        )
        notes.append(
            f"calibrated phases: projected as {spec.phases.count} equal phases of max_steps = "
            f"{spec.phases.max_steps:,} (the longest calibration can give), plus the calibration run ({spec.seeds} "
            f"members to {spec.phases.max_steps:,} steps, {len(spec.phases.eval_steps)} evaluations)"
        )
    else:
        ends = list(spec.phases.steps)
        calibration = None
    phases = []
    start = 0
    for index, end in enumerate(ends, start=1):
        phases.append(
            project_phase(
                index,
                start,
                end,
                sizes,
                workers,
                per_member_rate,
                evaluation.seconds,
                diagnostics.seconds,
                tm.checkpoint.seconds_per_member,
            )  # fmt: skip
        )
        start = end
    compile_seconds = tm.rate.warmup_seconds if compiled else 0.0

    if tm.rate.members < batch:
        notes.append(
            f"update steps measured at M = {tm.rate.members} member(s) and scaled per member to batches of {batch}"
        )
    notes.append(
        "evaluation counts every episode to its time limit "
        f"({episode_steps} steps): an upper bound, successful episodes end earlier"
    )
    if compiled:
        notes.append(f"compilation: {tm.rate.warmup_seconds:.0f} s measured, counted once per worker")
    if torch_device.type == "cpu" and workers > 1:
        notes.append(
            f"{workers} workers are projected as {workers} machines like this one; local CPU workers share its cores"
        )
    if structure:
        where = "the search space's upper bound" if spec.tuning is not None else "the largest in the design"
        member_axes = [name for name in spec.search_space.names if name not in STRUCTURAL_FIELDS]
        notes.append(
            f"structural axes: every configuration is measured as the costliest structure, {_structure_text(structure)}"
            f" (each {where}), so times and memory are upper bounds for the cheaper ones; the per-member axes "
            f"({', '.join(member_axes)}) change no cost"
        )
        if spec.tuning is None:
            notes.append(
                f"a worker batch holds configurations of one structure only: {len(sizes)} batches per phase of "
                f"≤ {batch} members, replaying the workers' claims over the design"
            )
    if spec.worker.members_per_worker % spec.seeds:
        notes.append(
            f"members_per_worker = {spec.worker.members_per_worker} is not a multiple of seeds = {spec.seeds}: a "
            f"worker claims whole configurations, so its batches hold {batch} members"
        )
    return LandscapePlan(
        name=spec.name,
        agent=spec.agent,
        dataset=spec.dataset,
        device=str(spec.device),
        device_name=_device_name(torch_device),
        workers=workers,
        seeds=spec.seeds,
        design_size=spec.design.size,
        members_per_worker=spec.worker.members_per_worker,
        batch_members=batch,
        synthetic_data=synthetic_data,
        calibrated=spec.phases.calibrate,
        training=tm.rate,
        memory=memory,
        evaluation=evaluation,
        diagnostics=diagnostics,
        checkpoint=tm.checkpoint,
        phases=tuple(phases),
        calibration=calibration,
        eval_setup_seconds=evaluation.setup_seconds(batch),
        compile_seconds=compile_seconds,
        measure_seconds=time.perf_counter() - started,
        notes=tuple(notes),
        structure=tuple(structure.items()),
    )


def _memory(
    spec: LandscapeSpec,
    agent: Agent,
    tm: _TrainingMeasurement,
    train: GoalDataset,
    val: GoalDataset,
    evaluation: EvaluationRate,
    rss_lane: int,
    diagnostics: DiagnosticsCost,
    device: torch.device,
    batch: int,
    available_ram: int | None,
) -> MemoryEstimate:
    measured = tm.rate.members
    state = tm.state_bytes_per_member
    host_dataset = _dataset_bytes(train) + _dataset_bytes(val)
    eval_host = evaluation.lanes(batch) * rss_lane
    diag_per_member = 4 * diagnostics.pairs + 4 * spec.diagnostics.batch_size * (spec.diagnostics.negatives + 1)
    if device.type == "cuda":
        peak_one, peak_m = int(tm.peak_one or 0), int(tm.peak_measured or 0)
        if measured > 1:
            per_member = max(0, (peak_m - peak_one) // (measured - 1))
        else:
            per_member = max(0, peak_one - tm.dataset_device_bytes)
        fixed = max(0, peak_one - per_member)
        diag_fixed = tm.dataset_device_bytes
        host_fixed = 0
        device_memory = int(torch.cuda.get_device_properties(device).total_memory)
        source = "GPU memory (total)"
    else:
        # Step transients A·min(M, chunk) + G·M from the tracked steps at M = 1 and at the measured M.
        one, at_m = tm.step_bytes_one, tm.step_bytes_measured
        chunk = tm.chunk_at_batch
        activation, growth = 0.0, float(one)
        if measured > 1 and min(measured, chunk) != measured:
            # one = A + G; at_m = A·c + G·M  →  A (c − M) = at_m − M·one
            c = min(measured, chunk)
            activation = max(0.0, (at_m - measured * one) / (c - measured))
            growth = max(0.0, one - activation)
        elif measured > 1:
            growth = at_m / measured
        per_member = state + int(round(growth))
        fixed = int(round(activation * min(chunk, batch))) + tm.dataset_device_bytes
        diag_fixed = 0
        host_fixed = host_dataset
        device_memory = available_ram
        source = "RAM available (MemAvailable)" if device.type == "cpu" else f"{device.type} memory (unknown)"
        if device.type != "cpu":
            device_memory, host_fixed = None, 0
    train_fixed, train_per_member = fixed, per_member
    diag_per = state + diag_per_member
    lane_bytes = rss_lane if device.type == "cpu" else 0  # the envs share a CPU device's RAM

    def need(m: int) -> int:
        envs = evaluation.lanes(m) * lane_bytes
        return host_fixed + envs + max(train_fixed + m * train_per_member, diag_fixed + m * diag_per)

    worker_measured = device.type == "cuda" and measured == batch
    worker = need(batch)
    if worker_measured:
        worker = host_fixed + max(int(tm.peak_measured or 0), diag_fixed + batch * diag_per)
    # One member alone: its training state and one step's tensors (on CUDA its peak above the dataset).
    if device.type == "cuda":
        one_member = max(0, int(tm.peak_one or 0) - tm.dataset_device_bytes)
    else:
        one_member = state + tm.step_bytes_one
    max_members = whole = None
    if device_memory is not None:
        slope = max(train_per_member, diag_per, 1)
        base = host_fixed + evaluation.max_envs * lane_bytes + max(train_fixed, diag_fixed)
        max_members = max(0, int((device_memory - base) // slope))
        while max_members > 0 and need(max_members) > device_memory:
            max_members -= 1
        whole = max_members // spec.seeds * spec.seeds
    return MemoryEstimate(
        method=tm.method,
        params_per_member=agent.layout.total,
        target_per_member=agent.target_layout.total if agent.target_layout is not None else 0,
        state_bytes_per_member=state,
        step_bytes_one_member=int(tm.step_bytes_one if device.type != "cuda" else (tm.peak_one or 0)),
        step_bytes_measured=int(tm.step_bytes_measured if device.type != "cuda" else (tm.peak_measured or 0)),
        measured_members=measured,
        dataset_device_bytes=tm.dataset_device_bytes,
        dataset_host_bytes=host_dataset,
        eval_env_host_bytes=eval_host,
        train_fixed_bytes=train_fixed,
        train_bytes_per_member=train_per_member,
        diagnostics_fixed_bytes=diag_fixed,
        diagnostics_bytes_per_member=diag_per,
        one_member_bytes=int(one_member),
        worker_members=batch,
        worker_bytes=int(worker),
        worker_measured=worker_measured,
        device_memory_bytes=device_memory,
        device_memory_source=source,
        max_members_per_worker=max_members,
        max_members_per_worker_whole=whole,
    )
