"""Training one batch of a phase: a set of configurations × every seed, as one batched model.

This is what a worker does with the trials it claimed, without any storage in sight: build the members, start them
from the phase's start checkpoints (phase 1: fresh initialisation from the seed), train them to the phase's end step,
evaluate them, and serialise their checkpoints.

Member identity (so a retried trial reproduces its numbers, alone or batched with any others):

- ``init_seed`` = the seed ``s`` (phase 1 initialisation; later phases start from a checkpoint);
- ``data_seed`` = a hash of ``(s, phase)``: every configuration of a phase sees the same minibatch stream for seed
  ``s`` (common random numbers across the design), and each phase draws fresh minibatches;
- evaluation episodes are seeded by the spec's ``eval_seed``: the same episodes for every member and phase;
- extraction diagnostics (:mod:`gcrl_hpo.training.diagnostics`) probe every member on the same fixed ``-val`` data.

Besides the probe's diagnostics, every member records its **training-time ESS** (``train_ess``): the ESS of
w = min(exp(α A), w_max) over the AWR advantages of its last training minibatch of the phase (the paper's
phase-resolved concentration table reads this "advantage/actor" vector of the phase's final step), and the vector
itself as ``train_advantage`` in the raw-array artifact. Its length is the training batch size.

**Snapshots and stopping.** With ``on_snapshot`` and ``snapshot_seconds > 0``, the training loop hands the trainer to
``on_snapshot(trainer, step)`` every ``snapshot_seconds`` of wall time, at step boundaries only (so a snapshot is
always a consistent state; the step after the last one counts too). ``resume`` continues training from snapshots
(:class:`~gcrl_hpo.training.snapshot.TrainingSnapshot`, one per point, all of one step) instead of the phase start:
the
parameters, targets, Adam moments and counters, step counters, divergence steps, every member's minibatch generator
and the last step's actor advantages are restored, so the job's result is the one of an uninterrupted run with the
same batch composition, bit for bit on a CPU. With a ``stop`` request (:mod:`gcrl_hpo.orchestration.stopping`), a signal
during training is noticed at the next step boundary: a last snapshot is written when there is time for it (the last
one's duration fits in what is left of :attr:`StopRequest.release_within`) and :class:`WorkerStopped` is raised.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent, AgentConfig
from gcrl_hpo.agents.hyper import config_value
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.loading import OfflineData
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.axes import PER_MEMBER_FIELDS, apply_point, member_hyper, structure_key
from gcrl_hpo.landscape.design import DesignPoint
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.metrics.awr_concentration import awr_concentration
from gcrl_hpo.orchestration.phase_training import SnapshotClock, train_steps
from gcrl_hpo.orchestration.stopping import StopRequest, WorkerStopped
from gcrl_hpo.storage.schema import trial_value
from gcrl_hpo.training.checkpoint import MemberCheckpoint, member_checkpoint_bytes, stack_checkpoints
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims
from gcrl_hpo.training.diagnostics import compute_diagnostics
from gcrl_hpo.training.snapshot import TrainingSnapshot, resume_from_snapshots, snapshot_state
from gcrl_hpo.training.train import Member, MemberTrainer


def member_data_seed(seed: int, phase: int) -> int:
    """The minibatch stream of seed ``s`` in phase ``phase`` (a 32-bit hash of both)."""
    return int(np.random.SeedSequence([int(seed), int(phase)]).generate_state(1)[0])


def point_config(spec: LandscapeSpec, point: DesignPoint) -> AgentConfig:
    """The whole agent configuration of a design point: the spec's agent config with the point's axis values."""
    return apply_point(spec.agent_config(), point.values)


def batch_config(spec: LandscapeSpec, points: Sequence[DesignPoint]) -> AgentConfig:
    """The agent configuration a batch of ``points`` trains with: the spec's agent config with the points' structural
    axis values (widths, batch size, latent size), which they must share; the per-member axes (η, α and
    :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS`) ride on each member (:func:`phase_members`)."""
    if not points:
        raise ValueError("a batch needs at least one design point")
    base = spec.agent_config()
    keys = {structure_key(point_config(spec, point)) for point in points}
    if len(keys) > 1:
        indices = [point.index for point in points]
        raise ValueError(f"configurations {indices} differ in a structural field and cannot train as one batch")
    structural = {name: value for name, value in points[0].values.items() if name not in PER_MEMBER_FIELDS}
    return apply_point(base, structural)


def phase_members(spec: LandscapeSpec, phase: int, points: Sequence[DesignPoint]) -> list[Member]:
    """The members of ``points`` in ``phase``: every point × every seed, in that order.

    A member carries, besides η and α, every per-member hyperparameter in which its configuration differs from the
    batch's (:func:`batch_config`); a 2-D (η, α) landscape's members carry none.
    """
    shared = dict(member_hyper(batch_config(spec, points))) if points else {}
    members = []
    for point in points:
        own = member_hyper(point_config(spec, point))
        hyper = tuple((name, value) for name, value in own if value != shared.get(name))
        members.extend(
            Member(
                init_seed=seed,
                data_seed=member_data_seed(seed, phase),
                learning_rate=point.learning_rate,
                awr_temperature=point.awr_temperature,
                hyper=hyper,
            )
            for seed in range(spec.seeds)
        )
    return members


def config_rows(position: int, seeds: int) -> list[int]:
    """The member rows of the ``position``-th point of a job (its seeds, in order)."""
    return [position * seeds + k for k in range(seeds)]


@dataclass
class ConfigResult:
    """Results of one configuration (one trial) over its seeds, and its members' checkpoints (bytes).

    ``diagnostics`` is ``{name: [value per seed]}`` of :data:`gcrl_hpo.metrics.diagnostic_names.DIAGNOSTIC_NAMES`
    (NaN for a diverged seed), ``diagnostic_arrays`` the raw per-seed arrays (:meth:`MemberDiagnostics.arrays`) and
    ``curves`` each seed's learning curve of the phase (:meth:`~gcrl_hpo.training.curves.TrainingCurves.member`).
    """

    config_index: int
    seeds: list[int]
    success: list[float]
    r_dist: list[float]
    diverged: list[bool]
    diverged_at: list[int]
    steps: list[int]
    checkpoints: list[bytes]
    diagnostics: dict[str, list[float]] = field(default_factory=dict)
    diagnostic_arrays: dict[str, np.ndarray] = field(default_factory=dict)
    curves: list[dict[str, Any]] = field(default_factory=list)

    @property
    def mean_success(self) -> float:
        """S̄_t(λ): the trial's value (``schema.trial_value``: rounded to the fraction it is)."""
        return trial_value(self.success)

    @property
    def mean_r_dist(self) -> float:
        return float(np.mean(self.r_dist))


@dataclass
class PhaseJobResult:
    configs: list[ConfigResult]
    train_seconds: float
    eval_seconds: float
    diagnostics_seconds: float = 0.0


def build_agent(spec: LandscapeSpec, data: OfflineData, points: Sequence[DesignPoint] | None = None) -> Agent:
    """The agent of a batch of ``points`` (:func:`batch_config`), or of the spec's agent config without points."""
    config = batch_config(spec, points) if points else spec.agent_config()
    return make_agent(spec.agent, config, data.train.obs_dim, data.train.action_dim)


def _training_time_ess(
    trainer: MemberTrainer, w_max: float | np.ndarray
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The last training step's actor advantages ``[M, B]``, each member's ESS of them at the full B (``train_ess``)
    and on the fixed subset of its first min(256, B) samples (``train_ess_256``: the paper logs the ESS on B = 256
    while its minibatch is 1,024; the samples are i.i.d. draws, so the first 256 are a uniform subset). NaN if
    diverged."""
    if trainer.last_actor_advantages is None:
        return None, None, None
    adv = trainer.last_actor_advantages.detach().to(torch.float64).cpu().numpy()
    w_max = np.broadcast_to(np.asarray(w_max, dtype=np.float64), adv.shape[:1])  # one ceiling, or each member's
    active = trainer.state.active.cpu().numpy()
    alpha = trainer.temperatures.detach().cpu().numpy()
    ess = np.full(adv.shape[0], np.nan)
    ess_256 = np.full(adv.shape[0], np.nan)
    for m in range(adv.shape[0]):
        if active[m] and np.isfinite(adv[m]).all():
            ess[m] = awr_concentration(adv[m], float(alpha[m]), float(w_max[m])).ess
            ess_256[m] = awr_concentration(adv[m, :256], float(alpha[m]), float(w_max[m])).ess
        else:
            adv[m] = np.nan
    return adv, ess, ess_256


def member_config_value(trainer: MemberTrainer, member: int, name: str) -> float:
    """Member ``member``'s value of a per-member hyperparameter (its own, else the batch agent's)."""
    values = trainer.hyper.get(name)
    if values is not None:
        return float(values[member])
    return float(config_value(trainer.agent.config, name))


def level_temperatures(trainer: MemberTrainer) -> dict[str, np.ndarray]:
    """HIQL's ``{"low": [M], "high": [M]}`` temperatures: each member's ``low_alpha`` / ``high_alpha`` where it or
    the batch agent sets one, else its α."""
    alpha = trainer.temperatures.detach().cpu().double().numpy()
    out = {}
    for level in ("low", "high"):
        values = np.array([member_config_value(trainer, m, f"{level}_alpha") for m in range(alpha.size)])
        out[level] = np.where(np.isnan(values), alpha, values)
    return out


def run_phase_job(
    spec: LandscapeSpec,
    data: OfflineData,
    phase: int,
    points: Sequence[DesignPoint],
    start_step: int,
    end_step: int,
    start_checkpoints: dict[int, MemberCheckpoint] | Sequence[dict[int, MemberCheckpoint] | None] | None,
    evaluator: RolloutEvaluator,
    on_progress: Callable[[int, int], None] | None = None,
    compile: bool = False,
    resume: Sequence[TrainingSnapshot] | None = None,
    on_snapshot: Callable[[MemberTrainer, int], None] | None = None,
    snapshot_seconds: float = 0.0,
    stop: StopRequest | None = None,
) -> PhaseJobResult:
    """Train ``points`` × ``spec.seeds`` members from ``start_step`` to ``end_step`` and evaluate them.

    Args:
        start_checkpoints: seed → the start checkpoint of that seed (the previous phase's best configuration), or
            one such dict per point (a tuning study's promoted configurations each continue their own), or ``None``
            in phase 1.
        on_progress: ``(steps_done, steps_total)`` during training.
        resume: continue from these snapshots (one per point, in order, all of one step) instead of the phase start.
        on_snapshot: ``(trainer, step)``: store a snapshot of the trainer's state at phase step ``step``.
        snapshot_seconds: wall seconds between snapshots (0: none).
        stop: the worker's stop request (checked at every step boundary during training).
    """
    agent, trainer, first_step = _build_trainer(
        spec, data, phase, points, start_step, end_step, start_checkpoints, compile, resume
    )
    clock = SnapshotClock(on_snapshot, snapshot_seconds) if on_snapshot is not None and snapshot_seconds > 0 else None
    start = time.perf_counter()
    train_steps(trainer, first_step, end_step, start_step, on_progress, clock, stop)
    if spec.device.startswith("cuda"):
        torch.cuda.synchronize()
    train_seconds = time.perf_counter() - start
    evaluation, eval_seconds, diagnostics, training_ess, diagnostics_seconds = _evaluate_and_diagnose(
        spec, data, agent, trainer, evaluator, end_step, clock, stop
    )
    configs = [
        _config_result(
            spec, phase, point, config_rows(position, spec.seeds), trainer, evaluation, diagnostics, training_ess
        )
        for position, point in enumerate(points)
    ]
    return PhaseJobResult(
        configs=configs,
        train_seconds=train_seconds,
        eval_seconds=eval_seconds,
        diagnostics_seconds=diagnostics_seconds,
    )


def _build_trainer(
    spec: LandscapeSpec,
    data: OfflineData,
    phase: int,
    points: Sequence[DesignPoint],
    start_step: int,
    end_step: int,
    start_checkpoints: dict[int, MemberCheckpoint] | Sequence[dict[int, MemberCheckpoint] | None] | None,
    compile: bool,
    resume: Sequence[TrainingSnapshot] | None,
) -> tuple[Agent, MemberTrainer, int]:
    """The batch's agent, its trainer (at the start state, or restored from ``resume``) and the first step."""
    agent = build_agent(spec, data, points)
    members = phase_members(spec, phase, points)
    state, first_step = _start_state(spec, points, members, start_step, end_step, start_checkpoints, resume)
    trainer = MemberTrainer(
        agent, data.train, members, device=spec.device, state=state, compile=compile, precision=spec.precision
    )
    if resume:
        resume_from_snapshots(trainer, list(resume))
    return agent, trainer, first_step


def _evaluate_and_diagnose(
    spec: LandscapeSpec,
    data: OfflineData,
    agent: Agent,
    trainer: MemberTrainer,
    evaluator: RolloutEvaluator,
    end_step: int,
    clock: SnapshotClock | None,
    stop: StopRequest | None,
) -> tuple[Any, float, Any, tuple, float]:
    """Evaluate the trained members and compute their diagnostics: ``(evaluation, eval seconds, diagnostics,
    training-time ESS, diagnostics seconds)``.

    Stopped here, after training, the finished training is kept (a snapshot at the end step, when it fits in the
    release budget), so the trial's next worker only evaluates."""
    try:
        start = time.perf_counter()
        evaluation = evaluator.evaluate(
            agent,
            trainer.state.params,
            episodes_per_task=spec.evaluation.episodes_per_task,
            seed=spec.evaluation.eval_seed,
            active=trainer.state.active,
        )
        eval_seconds = time.perf_counter() - start
        start = time.perf_counter()
        diagnostics, training_ess = _diagnose(spec, data, agent, trainer)
        diagnostics_seconds = time.perf_counter() - start
    except WorkerStopped:
        if clock is not None and stop is not None and clock.fits(stop):
            with stop.deferred():
                clock.take(trainer, end_step)
        raise
    return evaluation, eval_seconds, diagnostics, training_ess, diagnostics_seconds


def _start_state(spec, points, members, start_step, end_step, start_checkpoints, resume) -> tuple[Any, int]:
    """The trainer's initial state and first step: from the snapshots (``resume``), from the start checkpoints, or
    fresh (``None``) at ``start_step``."""
    if resume:
        if len(resume) != len(points):
            raise ValueError(f"{len(resume)} snapshots for {len(points)} points: pass one per point")
        first_step = resume[0].step
        if not start_step <= first_step <= end_step:
            raise ValueError(f"snapshot step {first_step} lies outside the phase's steps {start_step} … {end_step}")
        return snapshot_state(list(resume), spec.device), first_step
    if start_checkpoints is None:
        return None, start_step
    per_point = start_checkpoints if isinstance(start_checkpoints, Sequence) else [start_checkpoints] * len(points)
    if len(per_point) != len(points) or any(start is None for start in per_point):
        raise ValueError("pass one start (seed → checkpoint) per point, or one for all, or None for none")
    starts = [per_point[position] for position in range(len(points)) for _ in range(spec.seeds)]
    state = stack_checkpoints([start[m.init_seed] for start, m in zip(starts, members, strict=True)], spec.device)
    return state, start_step


def _diagnose(spec: LandscapeSpec, data: OfflineData, agent: Any, trainer: MemberTrainer) -> tuple[Any, tuple]:
    """The extraction diagnostics of every member at once, on one probe built from the -val split, and the
    training-time ESS ``(advantages, ess, ess_256)`` of the last minibatch."""
    # Each member's AWR weight ceiling (its own where w_max is an axis); the probe's goals follow the spec's sampling.
    w_max = np.array([member_config_value(trainer, m, "w_max") for m in range(len(trainer.members))], dtype=np.float64)
    probe = DiagnosticBatches.build(
        data.val,
        agent.config.sampling,
        batch_size=spec.diagnostics.batch_size,
        num_batches=spec.diagnostics.batches,
        num_negatives=spec.diagnostics.negatives,
        negatives=spec.diagnostics.negative_goals,
        xy_dims=maze_xy_dims(data.name),
        device=spec.device,
    )
    diagnostics = compute_diagnostics(
        agent,
        trainer.state.params,
        probe,
        trainer.temperatures,
        w_max=float(w_max[0]) if (w_max == w_max[0]).all() else w_max,  # one ceiling: stored as a float
        active=trainer.state.active,
        level_temperatures=level_temperatures(trainer) if agent.hierarchical else None,
    )
    return diagnostics, _training_time_ess(trainer, w_max)


def _config_result(spec, phase, point, rows, trainer, evaluation, diagnostics, training_ess) -> ConfigResult:
    """The results of one configuration: its members ``rows`` of the batch."""
    seeds = list(range(spec.seeds))
    train_adv, train_ess, train_ess_256 = training_ess
    config_diagnostics = diagnostics.select(rows)
    per_seed = config_diagnostics.per_member()
    arrays = config_diagnostics.arrays(seeds)
    if train_adv is not None:
        per_seed["train_ess"] = [float(train_ess[r]) for r in rows]
        per_seed["train_ess_256"] = [float(train_ess_256[r]) for r in rows]
        arrays["train_advantage"] = train_adv[rows].astype(np.float32)
    return ConfigResult(
        config_index=point.index,
        seeds=seeds,
        success=[float(evaluation.success[r]) for r in rows],
        r_dist=[float(evaluation.r_dist[r]) for r in rows],
        diverged=[bool(trainer.state.diverged_at[r] >= 0) for r in rows],
        diverged_at=[int(trainer.state.diverged_at[r]) for r in rows],
        steps=[int(trainer.state.steps[r]) for r in rows],
        checkpoints=[
            member_checkpoint_bytes(
                trainer,
                r,
                extra={"landscape": spec.name, "phase": phase, "config_index": point.index, "seed": seeds[k]},
            )
            for k, r in enumerate(rows)
        ],
        diagnostics=per_seed,
        diagnostic_arrays=arrays,
        curves=[trainer.curves.member(r) for r in rows],
    )
