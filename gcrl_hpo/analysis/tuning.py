"""The numbers of a tuning study's report (``gcrl-hpo report`` on a study made by ``gcrl-hpo tune``).

A tuning study's phases are phase studies like a landscape's (storage/SCHEMA.md, "Tuning studies"). Everything here
works on one table of its COMPLETE trials, :func:`tuning_trials` (one row per (phase, configuration)). Only
:func:`tuning_trials`, :func:`find_tuning_spec` and :func:`tuning_results` read the storage; the computations on the
table are :mod:`gcrl_hpo.analysis.tuning_trajectory`'s; nothing prints or writes files.

The computations (in :mod:`~gcrl_hpo.analysis.tuning_trajectory`):

* ``best_per_phase``: each phase's best configuration (mean success, ties by mean R_dist, then the lowest config
  index: the promotion order of :func:`gcrl_hpo.orchestration.manager.pick_best`) with every axis, its seed spread and
  how many configurations the phase trained.
* ``incumbent_trajectory``: after each COMPLETE trial, in completion order over all phases, the cumulative trials,
  member-steps and device-seconds and the incumbent so far (``incumbent_key``: a later phase beats any value of an
  earlier one, then mean success, then mean R_dist); ``trajectory_highlights`` keeps its first and last rows and every
  change of incumbent.
* ``compare_with_landscape``: the tuning study's final incumbent next to a landscape's best of its last phase.

Here:

* :func:`tuning_results`: all of the above for one stored tuning study (:func:`find_tuning_spec` tells a tuning study
  from a landscape), with each phase's progress and what is missing, as a :class:`TuningResults`; the report's files
  are :mod:`gcrl_hpo.analysis.tuning_report`.

Conventions (the report's captions repeat them):

* **Seed spread** is the population standard deviation over the seeds (``ddof = 0``, ``SEED_STD_DDOF``), as in the
  rest of the analysis.
* **Member-steps** of a trial: ``len(seeds) × (end_step − start_step)`` of its phase. A trial that resumed from a
  mid-phase snapshot (or a retry copy of one that died) still counts its phase's full steps: it is the
  configuration's result for the whole phase, and the steps lost by the dead attempt are not recorded anywhere.
  Promoted configurations (halving) count only their own phase's steps, not those of the phases they continue.
* **Device-seconds**: each seed records the wall time ``train_seconds`` of the training batch it was part of, so the
  trials of one batch share it. A batch is identified by ``(phase, worker, train_seconds[0])``
  (``batch_key``) and counted once, at the completion of its first trial in completion order (its training
  had ended by then); the batch's other trials add 0 s. Evaluation seconds are not counted.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import optuna
import pandas as pd

from gcrl_hpo.analysis.tuning_trajectory import (
    best_per_phase,
    compare_with_landscape,
    incumbent_trajectory,
    seed_std,
    trajectory_highlights,
)
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.orchestration.manager import load_landscape_spec
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import PARAM_NAMES, TrialAttr, completed_configs, read_landscape, trial_record

if TYPE_CHECKING:
    from gcrl_hpo.landscape.spec import LandscapeSpec
    from gcrl_hpo.storage.schema import LandscapeRecord

__all__ = [
    "TRIAL_COLUMNS",
    "FinalIncumbent",
    "PhaseProgress",
    "TuningResults",
    "TuningTotals",
    "find_tuning_spec",
    "phase_progress",
    "tuning_results",
    "tuning_trials",
]

#: The columns of :func:`tuning_trials` besides one per axis (after ``config_index``).
TRIAL_COLUMNS: list[str] = [
    "phase",
    "start_step",
    "end_step",
    "phase_complete",
    "trial_number",
    "config_index",
    "value",
    "r_dist_mean",
    "seed_std",
    "seeds",
    "success",
    "r_dist",
    "train_seconds",
    "worker",
    "datetime_complete",
    "resumed_from_step",
]


# ---------------------------------------------------------------------------------------------------------------------
# Reading


def _axes(spec: Mapping[str, Any] | None, params: Sequence[Mapping[str, Any]]) -> list[str]:
    """The axes: η and α where the trials carry them, then the spec's other search-space axes, then any other param."""
    space = list(((spec or {}).get("search_space") or {}).keys())
    seen = {name for p in params for name in p}
    ordered = [n for n in PARAM_NAMES if n in seen] + [n for n in space if n not in PARAM_NAMES]
    return ordered + sorted(seen - set(ordered))


def tuning_trials(storage: Any, name: str) -> tuple[pd.DataFrame, list[str]]:
    """The COMPLETE trials of every phase of ``name`` (a tuning study or a landscape), one row per (phase,
    configuration), and the axis names (one column each, after ``config_index``).

    Columns: :data:`TRIAL_COLUMNS` with the axes inserted; ``seeds``, ``success``, ``r_dist``, ``train_seconds`` are
    per-seed tuples, ``seed_std`` is :func:`seed_std` of ``success``, ``resumed_from_step`` the snapshot step a trial
    resumed from (``None``: it trained from its phase start). Sorted by phase, then config index. A phase with two
    COMPLETE trials of one configuration counts the earliest (with a warning), as the landscape analysis does.
    """
    record = read_landscape(storage, name)
    rows: list[dict[str, Any]] = []
    for phase in record.phases:
        study = optuna.load_study(study_name=phase.study_name, storage=storage)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            trials = completed_configs(study, strict=False)
        for trial in trials.values():
            result = trial_record(trial)
            resumed = trial.user_attrs.get(TrialAttr.RESUMED_FROM) or {}
            rows.append(
                {
                    "phase": phase.phase,
                    "start_step": phase.start_step,
                    "end_step": phase.end_step,
                    "phase_complete": phase.complete,
                    "trial_number": result.number,
                    "config_index": result.config_index,
                    "params": dict(result.params),
                    "value": float(result.value) if result.value is not None else math.nan,
                    "r_dist_mean": result.mean_r_dist if result.mean_r_dist is not None else math.nan,
                    "seed_std": seed_std(result.success),
                    "seeds": result.seeds,
                    "success": result.success,
                    "r_dist": result.r_dist,
                    "train_seconds": result.train_seconds,
                    "worker": result.worker,
                    "datetime_complete": trial.datetime_complete,
                    "resumed_from_step": resumed.get("step") if isinstance(resumed, Mapping) else None,
                }
            )
    axes = _axes(record.spec, [row["params"] for row in rows])
    for row in rows:
        params = row.pop("params")
        for axis in axes:
            row[axis] = params.get(axis)
    at = TRIAL_COLUMNS.index("config_index") + 1
    columns = [*TRIAL_COLUMNS[:at], *axes, *TRIAL_COLUMNS[at:]]
    table = pd.DataFrame(rows, columns=columns)
    return table.sort_values(["phase", "config_index"], kind="stable").reset_index(drop=True), axes


# ---------------------------------------------------------------------------------------------------------------------
# One stored tuning study: what its report shows


def find_tuning_spec(storage: str | None, landscapes: Sequence[str]) -> LandscapeSpec | None:
    """The stored spec of the one name in ``landscapes`` that is a tuning study (its spec has a ``tuning`` entry).

    ``storage`` is the storage URL (``None``: the default). ``None`` when no name is a tuning study, or when the
    storage or a name cannot be read (the landscape report's own errors name them); a tuning study among several
    names is a :class:`GcrlHpoError` (it is reported on its own)."""
    try:
        rdb = open_storage(storage, create=False)
    except GcrlHpoError:
        return None
    tuning = {}
    for name in landscapes:
        try:
            spec = load_landscape_spec(rdb, name)
        except (GcrlHpoError, KeyError, ValueError, TypeError):
            continue
        if spec.tuning is not None:
            tuning[name] = spec
    if not tuning:
        return None
    if len(landscapes) > 1:
        raise GcrlHpoError(
            f"{', '.join(tuning)} is a tuning study (`gcrl-hpo tune`): report it on its own, e.g. "
            f"`gcrl-hpo report {next(iter(tuning))} --out DIR` (compare it with a landscape by --compare LANDSCAPE)"
        )
    return next(iter(tuning.values()))


@dataclass(frozen=True)
class PhaseProgress:
    """How far one phase of a tuning study got: ``done`` of its ``size`` configurations COMPLETE; ``state`` is
    ``"not started"`` (no phase study yet, ``steps`` is ``None``), ``"running"`` or ``"complete"``; ``steps`` is
    ``(start_step, end_step)``."""

    phase: int
    steps: tuple[int, int] | None
    done: int
    size: int
    state: str


@dataclass(frozen=True)
class TuningTotals:
    """Over every COMPLETE trial: how many, their member-steps and their device-seconds (each batch once)."""

    trials: int
    member_steps: int
    seconds: float


@dataclass(frozen=True)
class FinalIncumbent:
    """The incumbent after the last COMPLETE trial (:func:`incumbent_trajectory`'s last row): its trial, phase,
    config index, mean success, seed spread, mean R_dist and axis values (``params``, by axis)."""

    trial: int
    phase: int
    config: int
    value: float
    seed_std: float
    r_dist: float
    params: dict[str, Any]


@dataclass
class TuningResults:
    """The numbers of one tuning study's report (:func:`tuning_results`).

    ``best`` is :func:`best_per_phase`, ``trajectory`` :func:`incumbent_trajectory` (every COMPLETE trial, not empty),
    ``highlights`` :func:`trajectory_highlights`; ``comparison`` is :func:`compare_with_landscape` with the compared
    landscape's name under ``"landscape"`` (``None`` without a landscape to compare with); ``missing`` names each
    phase that is not complete and a compared landscape whose last phase is not."""

    spec: LandscapeSpec
    axes: list[str]
    best: pd.DataFrame
    trajectory: pd.DataFrame
    highlights: pd.DataFrame
    phases: list[PhaseProgress]
    comparison: dict[str, Any] | None
    missing: list[str]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def totals(self) -> TuningTotals:
        return TuningTotals(
            trials=int(len(self.trajectory)),
            member_steps=int(self.trajectory["cum_member_steps"].iloc[-1]),
            seconds=float(self.trajectory["cum_seconds"].iloc[-1]),
        )

    @property
    def final(self) -> FinalIncumbent:
        last = self.trajectory.iloc[-1]
        return FinalIncumbent(
            trial=int(last["incumbent_trial"]),
            phase=int(last["incumbent_phase"]),
            config=int(last["incumbent_config"]),
            value=float(last["incumbent_value"]),
            seed_std=float(last["incumbent_seed_std"]),
            r_dist=float(last["incumbent_r_dist"]),
            params={axis: last[f"incumbent_{axis}"] for axis in self.axes},
        )

    @property
    def incumbent_changes(self) -> int:
        """How many trials changed the incumbent (the first trial included)."""
        return int(self.trajectory["incumbent_changed"].sum())


def phase_progress(spec: LandscapeSpec, record: LandscapeRecord, trials: pd.DataFrame) -> list[PhaseProgress]:
    """Each of ``spec``'s phases: its stored steps and state (``record``: the study's phase records) and how many of
    the configurations it trains (:meth:`TuningSpec.phase_size`) are COMPLETE in ``trials``."""
    assert spec.tuning is not None
    stored = {p.phase: p for p in record.phases}
    out = []
    for phase in range(1, spec.num_phases + 1):
        p = stored.get(phase)
        out.append(
            PhaseProgress(
                phase=phase,
                steps=None if p is None else (p.start_step, p.end_step),
                done=int((trials["phase"] == phase).sum()),
                size=spec.tuning.phase_size(phase),
                state="not started" if p is None else ("complete" if p.complete else "running"),
            )
        )
    return out


def tuning_results(storage: Any, spec: LandscapeSpec, compare: str | None = None) -> TuningResults:
    """The numbers of the report on tuning study ``spec.name`` (``storage``: the Optuna storage), with ``compare``
    (a landscape of the same storage) next to its final incumbent.

    A study without a COMPLETE trial, ``compare`` naming the study itself, or a landscape that cannot be compared
    (:func:`compare_with_landscape`): a :class:`GcrlHpoError`."""
    name = spec.name
    record = read_landscape(storage, name)
    trials, axes = tuning_trials(storage, name)
    if trials.empty:
        raise GcrlHpoError(f"tuning study {name!r} has no COMPLETE trial yet: nothing to report (`gcrl-hpo tune`)")
    trajectory = incumbent_trajectory(trials, axes)
    comparison = None
    if compare is not None:
        if compare == name:
            raise GcrlHpoError(f"--compare {compare}: compare the tuning study with another landscape")
        other, other_axes = tuning_trials(storage, compare)
        try:
            comparison = {"landscape": compare, **compare_with_landscape(trials, other, axes, other_axes)}
        except ValueError as err:
            raise GcrlHpoError(f"--compare {compare}: {err}") from None
    phases = phase_progress(spec, record, trials)
    missing = [
        f"phase {p.phase}: {p.state}, {p.done} of {p.size} configurations COMPLETE"
        for p in phases
        if p.state != "complete"
    ]
    if comparison is not None and not comparison["landscape_phase_complete"]:
        missing.append(f"{compare}: its last phase with results (phase {comparison['landscape_phase']}) is incomplete")
    return TuningResults(
        spec=spec,
        axes=axes,
        best=best_per_phase(trials, axes),
        trajectory=trajectory,
        highlights=trajectory_highlights(trajectory),
        phases=phases,
        comparison=comparison,
        missing=missing,
    )
