"""From measured costs to a landscape's phases: worker batches, member-steps and wall seconds per phase.

Pure arithmetic: a phase's ``design × seeds`` members are claimed in batches of whole configurations, the batches run
in rounds of N workers, each round as long as its largest batch; a calibrated spec adds its calibration run.
"""

from __future__ import annotations

from collections.abc import Callable

from gcrl_hpo.landscape.phases import split_phases
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.orchestration.plan.results import CheckpointCost, DiagnosticsCost, EvaluationRate, PhasePlan

__all__ = ["batch_sizes", "calibration_phase", "phase_ends", "project_phase", "project_phases"]


def batch_sizes(design_size: int, seeds: int, members_per_worker: int) -> list[int]:
    """Member counts of a phase's worker batches in claim order: whole configurations, ⌊mpw / seeds⌋ per batch."""
    per_claim = max(1, members_per_worker // seeds)
    full, rest = divmod(design_size, per_claim)
    return [per_claim * seeds] * full + ([rest * seeds] if rest else [])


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
    slowdown: float = 1.0,
) -> PhasePlan:
    """One phase's wall times: batches in rounds of ``workers``, each round as long as its largest batch, every cost
    ``slowdown`` times what was measured (local workers sharing the cores: :mod:`.contention`)."""
    steps = end_step - start_step
    rounds = [batches[i : i + workers] for i in range(0, len(batches), workers)]

    def wall(cost: Callable[[int], float]) -> float:
        return slowdown * sum(max(cost(m) for m in group) for group in rounds)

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


def phase_ends(spec: LandscapeSpec) -> list[int]:
    """The end step of every phase: the spec's steps, or for a calibrated spec ``max_steps`` split into ``count``
    equal phases (the longest the calibration can give)."""
    if spec.phases.calibrate:
        return split_phases(spec.phases.max_steps, spec.phases.count)
    return list(spec.phases.steps)


def calibration_phase(spec: LandscapeSpec, member_steps_per_s: float, evaluation: EvaluationRate) -> PhasePlan | None:
    """A calibrated spec's calibration run as phase 0 (``seeds`` members to ``max_steps``, an evaluation at every
    step of its grid, no diagnostics or checkpoints); ``None`` for a spec without calibration."""
    if not spec.phases.calibrate:
        return None
    return PhasePlan(
        phase=0,
        start_step=0,
        end_step=spec.phases.max_steps,
        members=spec.seeds,
        batches=(spec.seeds,),
        rounds=1,
        train_seconds=spec.seeds * spec.phases.max_steps / member_steps_per_s,
        eval_seconds=len(spec.phases.eval_steps) * evaluation.seconds(spec.seeds),
        diagnostics_seconds=0.0,
        checkpoint_seconds=0.0,
    )


def project_phases(
    spec: LandscapeSpec,
    batches: list[int],
    workers: int,
    member_steps_per_s: float,
    evaluation: EvaluationRate,
    diagnostics: DiagnosticsCost,
    checkpoint: CheckpointCost,
    slowdown: float = 1.0,
) -> list[PhasePlan]:
    """Every phase of the spec (:func:`phase_ends`), each from the previous one's end step, of these batches."""
    phases = []
    start = 0
    for index, end in enumerate(phase_ends(spec), start=1):
        phases.append(
            project_phase(
                index,
                start,
                end,
                batches,
                workers,
                member_steps_per_s,
                evaluation.seconds,
                diagnostics.seconds,
                checkpoint.seconds_per_member,
                slowdown,
            )
        )
        start = end
    return phases
