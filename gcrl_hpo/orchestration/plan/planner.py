"""``plan_landscape``: measure what a landscape costs on one device and project it onto its phases and workers.

:func:`plan_landscape` applies the call's overrides to the spec, loads (or synthesises) the data, measures training,
evaluation and diagnostics on the costliest structure (reusing a :class:`MeasurementCache`), estimates the memory,
projects every phase and writes the notes. It writes nothing: no storage is opened, no artifact, no file.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.landscape.axes import STRUCTURAL_FIELDS
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.plan.cache import MeasurementCache, cache_key
from gcrl_hpo.orchestration.plan.contention import background_cpus, cpu_slowdown
from gcrl_hpo.orchestration.plan.data import (
    SYNTHETIC_EPISODE_STATES,
    SYNTHETIC_STATES,
    env_info,
    synthetic_goal_dataset,
)
from gcrl_hpo.orchestration.plan.errors import PlanError
from gcrl_hpo.orchestration.plan.formatting import structure_text
from gcrl_hpo.orchestration.plan.machine import available_ram, check_device, device_name, worker_import_seconds
from gcrl_hpo.orchestration.plan.measure_diagnostics import measure_diagnostics
from gcrl_hpo.orchestration.plan.measure_evaluation import measure_evaluation
from gcrl_hpo.orchestration.plan.measure_training import CPU_MEASURE_MEMBERS, TrainingMeasurement, measure_training
from gcrl_hpo.orchestration.plan.memory import estimate_memory
from gcrl_hpo.orchestration.plan.projection import calibration_phase, project_phases
from gcrl_hpo.orchestration.plan.results import (
    DiagnosticsCost,
    EvaluationRate,
    LandscapePlan,
    MemoryEstimate,
)
from gcrl_hpo.orchestration.plan.structure import costliest_config, structure_batches

__all__ = ["plan_landscape"]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class _Setup:
    """What a plan measures: the spec with the call's overrides, its device, the costliest structure's config and
    agent, the training and validation data, the env's sizes, the phase's worker batches."""

    spec: LandscapeSpec
    device: torch.device
    config: AgentConfig
    structure: dict[str, int]
    agent: Agent
    train: GoalDataset
    val: GoalDataset
    obs_dim: int
    action_dim: int
    episode_steps: int
    batches: tuple[int, ...]
    synthetic_data: bool
    load_seconds: float = 0.0

    @property
    def batch(self) -> int:
        """The largest worker batch (without structural axes the first batch, a full one)."""
        return max(self.batches)


def _check_counts(workers: int, measure_steps: int) -> None:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise PlanError(f"workers = {workers!r}: must be a positive integer")
    if isinstance(measure_steps, bool) or not isinstance(measure_steps, int) or measure_steps < 1:
        raise PlanError(f"measure_steps = {measure_steps!r}: must be a positive integer")


def _with_overrides(
    spec: LandscapeSpec,
    device: str | None,
    dataset_dir: str | None,
    members_per_worker: int | None,
    compile: bool | None,
) -> LandscapeSpec:
    """The spec with every override that is not ``None``."""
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
    return dataclasses.replace(spec, **changes) if changes else spec


def _datasets(
    spec: LandscapeSpec,
    synthetic_data: bool,
    synthetic_states: int,
    obs_dim: int,
    action_dim: int,
    cache: MeasurementCache,
    progress: Progress,
) -> tuple[GoalDataset, GoalDataset, list[str], float]:
    """The training and validation data (loaded, or synthetic of the env's sizes), the notes they call for, and the
    seconds loading them took (0 for synthetic data)."""
    if not synthetic_data:
        from gcrl_hpo.data.loading import load_offline_data

        progress(f"loading {spec.dataset}")
        start = time.perf_counter()
        data = load_offline_data(spec.dataset, spec.dataset_dir, download=False)
        return data.train, data.val, [], time.perf_counter() - start
    key = (obs_dim, action_dim, synthetic_states)
    if key not in cache.datasets:
        progress(f"synthetic data: {synthetic_states:,} states of {obs_dim} / {action_dim} dims")
        cache.datasets[key] = (
            synthetic_goal_dataset(obs_dim, action_dim, synthetic_states),
            synthetic_goal_dataset(obs_dim, action_dim, max(2 * SYNTHETIC_EPISODE_STATES, synthetic_states // 10)),
        )
    train, val = cache.datasets[key]
    note = (
        f"synthetic data: update steps measured on random data of {spec.dataset_name.env_name}'s sizes (obs "
        f"{obs_dim}, action {action_dim}; {train.num_states:,} training states), not on {spec.dataset}"
    )
    return train, val, [note], 0.0


def _setup(
    spec: LandscapeSpec,
    device: torch.device,
    synthetic_data: bool,
    synthetic_states: int,
    cache: MeasurementCache,
    progress: Progress,
) -> tuple[_Setup, list[str]]:
    """The plan's :class:`_Setup` and the data's notes."""
    obs_dim, action_dim, env_limit = env_info(spec.dataset_name)
    train, val, notes, load_seconds = _datasets(
        spec, synthetic_data, synthetic_states, obs_dim, action_dim, cache, progress
    )
    # Structural axes: measure the costliest structure (an upper bound for the others); batches hold one structure.
    config, structure = costliest_config(spec)
    agent = make_agent(spec.agent, config, train.obs_dim, train.action_dim)
    setup = _Setup(
        spec=spec,
        device=device,
        config=config,
        structure=structure,
        agent=agent,
        train=train,
        val=val,
        obs_dim=obs_dim,
        action_dim=action_dim,
        episode_steps=spec.evaluation.max_episode_steps or env_limit,
        batches=tuple(structure_batches(spec)),
        synthetic_data=synthetic_data,
        load_seconds=load_seconds,
    )
    return setup, notes


def _cached_training(
    setup: _Setup,
    measure_members: int | None,
    measure_steps: int,
    measure_seconds: float,
    cache: MeasurementCache,
    progress: Progress,
) -> TrainingMeasurement:
    """The training measurement at ``measure_members`` members (default: min(batch, 8) off CUDA, the batch on it)."""
    spec, device, train, batch = setup.spec, setup.device, setup.train, setup.batch
    if measure_members is None:
        measure_members = min(batch, CPU_MEASURE_MEMBERS) if device.type != "cuda" else batch
    measure_members = max(1, min(int(measure_members), batch))
    compiled = spec.worker.compile
    key = cache_key(spec.agent, setup.config.to_dict(), train.obs_dim, train.action_dim, train.num_states,
                    str(device), measure_members, batch, compiled, measure_steps, spec.precision)  # fmt: skip
    if key not in cache.training:
        cache.training[key] = measure_training(
            setup.agent,
            train,
            device,
            measure_members,
            batch,
            compiled,
            measure_steps,
            measure_seconds,
            progress,
            spec.precision,
        )
    return cache.training[key]


def _cached_evaluation(setup: _Setup, cache: MeasurementCache, progress: Progress) -> tuple[EvaluationRate, int]:
    """The evaluation rate of a batch and the host bytes of one env lane."""
    spec, device, batch = setup.spec, setup.device, setup.batch
    actor_key = [list(setup.config.actor_hidden), setup.obs_dim, setup.action_dim]
    key = cache_key(spec.dataset, actor_key, spec.evaluation.to_dict(), setup.episode_steps, batch, str(device))
    if key not in cache.evaluation:
        cache.evaluation[key] = measure_evaluation(
            spec, spec.dataset_name, setup.agent, device, batch, setup.episode_steps, progress
        )
    return cache.evaluation[key]


def _cached_diagnostics(setup: _Setup, cache: MeasurementCache, progress: Progress) -> DiagnosticsCost:
    """The diagnostics cost of one phase job."""
    spec, name, device = setup.spec, setup.spec.dataset_name, setup.device
    data = spec.dataset if not setup.synthetic_data else name.family
    key = cache_key(spec.agent, setup.config.to_dict(), setup.obs_dim, setup.action_dim, setup.val.num_states,
                    spec.diagnostics.to_dict(), str(device), data)  # fmt: skip
    if key not in cache.diagnostics:
        cache.diagnostics[key] = measure_diagnostics(spec, name, setup.agent, setup.val, device, progress)
    return cache.diagnostics[key]


def _notes(setup: _Setup, tm: TrainingMeasurement, workers: int) -> list[str]:
    """What the projection assumes: calibration, per-member scaling, evaluation bounds, compilation, structures."""
    spec, batch, structure = setup.spec, setup.batch, setup.structure
    notes: list[str] = []
    if spec.phases.calibrate:
        notes.append(
            f"calibrated phases: projected as {spec.phases.count} equal phases of max_steps = "
            f"{spec.phases.max_steps:,} (the longest calibration can give), plus the calibration run ({spec.seeds} "
            f"members to {spec.phases.max_steps:,} steps, {len(spec.phases.eval_steps)} evaluations)"
        )
    if tm.rate.members < batch:
        notes.append(
            f"update steps measured at M = {tm.rate.members} member(s) and scaled per member to batches of {batch}"
        )
    notes.append(
        "evaluation counts every episode to its time limit "
        f"({setup.episode_steps} steps): an upper bound, successful episodes end earlier"
    )
    if spec.worker.compile:
        notes.append(f"compilation: {tm.rate.warmup_seconds:.0f} s measured, counted once per worker")
    if structure:
        where = "the search space's upper bound" if spec.tuning is not None else "the largest in the design"
        member_axes = [name for name in spec.search_space.names if name not in STRUCTURAL_FIELDS]
        notes.append(
            f"structural axes: every configuration is measured as the costliest structure, {structure_text(structure)}"
            f" (each {where}), so times and memory are upper bounds for the cheaper ones; the per-member axes "
            f"({', '.join(member_axes)}) change no cost"
        )
        if spec.tuning is None:
            notes.append(
                f"a worker batch holds configurations of one structure only: {len(setup.batches)} batches per phase "
                f"of ≤ {batch} members, replaying the workers' claims over the design"
            )
    if spec.worker.members_per_worker % spec.seeds:
        notes.append(
            f"members_per_worker = {spec.worker.members_per_worker} is not a multiple of seeds = {spec.seeds}: a "
            f"worker claims whole configurations, so its batches hold {batch} members"
        )
    return notes


def _landscape_plan(
    setup: _Setup,
    workers: int,
    tm: TrainingMeasurement,
    memory: MemoryEstimate,
    evaluation: EvaluationRate,
    diagnostics: DiagnosticsCost,
    notes: list[str],
    started: float,
    startup_seconds: float = 0.0,
    background: float = 0.0,
    slowdown: float = 1.0,
) -> LandscapePlan:
    """The plan: the measurements, every phase projected (and a calibrated spec's calibration run), the notes."""
    spec, batch = setup.spec, setup.batch
    rate = tm.rate.member_steps_per_s
    return LandscapePlan(
        name=spec.name,
        agent=spec.agent,
        dataset=spec.dataset,
        device=str(spec.device),
        device_name=device_name(setup.device),
        workers=workers,
        seeds=spec.seeds,
        design_size=spec.design.size,
        members_per_worker=spec.worker.members_per_worker,
        batch_members=batch,
        synthetic_data=setup.synthetic_data,
        calibrated=spec.phases.calibrate,
        training=tm.rate,
        memory=memory,
        evaluation=evaluation,
        diagnostics=diagnostics,
        checkpoint=tm.checkpoint,
        phases=tuple(
            project_phases(spec, list(setup.batches), workers, rate, evaluation, diagnostics, tm.checkpoint, slowdown)
        ),
        calibration=calibration_phase(spec, rate, evaluation),
        eval_setup_seconds=evaluation.setup_seconds(batch),
        compile_seconds=tm.rate.warmup_seconds if spec.worker.compile else 0.0,
        measure_seconds=time.perf_counter() - started,
        notes=tuple(notes),
        structure=tuple(setup.structure.items()),
        startup_seconds=startup_seconds,
        background_cpus=background,
        cpu_slowdown=slowdown,
    )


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
    """Measure what ``spec`` costs on ``device`` and project it (see :mod:`gcrl_hpo.orchestration.plan`). Writes
    nothing.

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
    _check_counts(workers, measure_steps)
    spec = _with_overrides(spec, device, dataset_dir, members_per_worker, compile)
    torch_device = check_device(spec.device)
    cache = cache or MeasurementCache()
    ram = available_ram()
    setup, notes = _setup(spec, torch_device, synthetic_data, synthetic_states, cache, progress)
    tm = _cached_training(setup, measure_members, measure_steps, measure_seconds, cache, progress)
    evaluation, rss_lane = _cached_evaluation(setup, cache, progress)
    diagnostics = _cached_diagnostics(setup, cache, progress)
    memory = estimate_memory(
        spec, setup.agent, tm, setup.train, setup.val, evaluation, rss_lane, diagnostics, torch_device, setup.batch, ram
    )
    notes += _notes(setup, tm, workers)
    startup = 0.0
    if workers > 1:  # N worker processes start together: each imports torch and the worker, then loads its data
        if cache.worker_import_seconds is None:
            progress("worker start-up: importing the worker in a fresh interpreter")
            cache.worker_import_seconds = worker_import_seconds()
        startup = cache.worker_import_seconds + setup.load_seconds
        notes.append(f"worker start-up: {startup:.1f} s measured (imports and loading the data), counted once")
    background, slowdown = 0.0, 1.0
    if torch_device.type == "cpu":  # the workers are this machine's processes, beside its other work
        if cache.background_cpus is None:
            progress("other work on this machine: its busy cores over 1 s")
            cache.background_cpus = background_cpus()
        background = cache.background_cpus
        slowdown = cpu_slowdown(workers, torch.get_num_threads(), background)
        notes.append(
            f"local CPU workers: {workers} process(es) of {max(1, (os.cpu_count() or 1) // workers)} torch thread(s) "
            f"on {os.cpu_count()} cores beside {background:.1f} busy with other work (measured): projected "
            f"{slowdown:.2f}× the measured times"
        )
    return _landscape_plan(
        setup, workers, tm, memory, evaluation, diagnostics, notes, started, startup, background, slowdown
    )
