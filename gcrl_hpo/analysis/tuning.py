"""The numbers of a tuning study's report (``gcrl-hpo report`` on a study made by ``gcrl-hpo tune``).

A tuning study's phases are phase studies like a landscape's (storage/SCHEMA.md, "Tuning studies"). Everything here
works on one table of its COMPLETE trials, :func:`tuning_trials` (one row per (phase, configuration)). Only
:func:`tuning_trials`, :func:`find_tuning_spec` and :func:`tuning_results` read the storage; nothing here prints or
writes files:

* :func:`best_per_phase`: each phase's best configuration (mean success, ties by mean R_dist, then the lowest config
  index: the promotion order of :func:`gcrl_hpo.orchestration.manager.pick_best`) with every axis, its seed spread and
  how many configurations the phase trained.
* :func:`incumbent_trajectory`: after each COMPLETE trial, in completion order over all phases, the cumulative trials,
  member-steps and device-seconds and the incumbent so far (:func:`incumbent_key`: a later phase beats any value of
  an earlier one, then mean success, then mean R_dist); :func:`trajectory_highlights` keeps its first and last rows
  and every change of incumbent.
* :func:`compare_with_landscape`: the tuning study's final incumbent next to a landscape's best of its last phase.
* :func:`tuning_results`: all of the above for one stored tuning study (:func:`find_tuning_spec` tells a tuning study
  from a landscape), with each phase's progress and what is missing, as a :class:`TuningResults`; the report's files
  are :mod:`gcrl_hpo.analysis.tuning_report`.

Conventions (the report's captions repeat them):

* **Seed spread** is the population standard deviation over the seeds (``ddof = 0``, :data:`SEED_STD_DDOF`), as in
  the rest of the analysis.
* **Member-steps** of a trial: ``len(seeds) × (end_step − start_step)`` of its phase. A trial that resumed from a
  mid-phase snapshot (or a retry copy of one that died) still counts its phase's full steps: it is the
  configuration's result for the whole phase, and the steps lost by the dead attempt are not recorded anywhere.
  Promoted configurations (halving) count only their own phase's steps, not those of the phases they continue.
* **Device-seconds**: each seed records the wall time ``train_seconds`` of the training batch it was part of, so the
  trials of one batch share it. A batch is identified by ``(phase, worker, train_seconds[0])``
  (:func:`batch_key`) and counted once, at the completion of its first trial in completion order (its training
  had ended by then); the batch's other trials add 0 s. Evaluation seconds are not counted.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import optuna
import pandas as pd

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.orchestration.manager import load_landscape_spec
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import PARAM_NAMES, TrialAttr, completed_configs, read_landscape, trial_record

if TYPE_CHECKING:
    from gcrl_hpo.landscape.spec import LandscapeSpec
    from gcrl_hpo.storage.schema import LandscapeRecord

__all__ = [
    "SEED_STD_DDOF",
    "TRAJECTORY_COLUMNS",
    "TRIAL_COLUMNS",
    "FinalIncumbent",
    "PhaseProgress",
    "TuningResults",
    "TuningTotals",
    "batch_key",
    "best_per_phase",
    "compare_with_landscape",
    "find_tuning_spec",
    "incumbent_key",
    "incumbent_trajectory",
    "member_steps",
    "phase_progress",
    "seed_std",
    "total_member_steps",
    "trajectory_highlights",
    "tuning_results",
    "tuning_trials",
]

#: The delta degrees of freedom of the per-seed standard deviation (0: population).
SEED_STD_DDOF = 0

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

#: The columns of :func:`incumbent_trajectory` besides the incumbent's axes (``incumbent_<axis>``, at the end).
TRAJECTORY_COLUMNS: list[str] = [
    "order",
    "datetime_complete",
    "phase",
    "trial_number",
    "config_index",
    "value",
    "seed_std",
    "r_dist_mean",
    "member_steps",
    "batch",
    "batch_seconds",
    "cum_trials",
    "cum_member_steps",
    "cum_seconds",
    "incumbent_changed",
    "incumbent_phase",
    "incumbent_trial",
    "incumbent_config",
    "incumbent_value",
    "incumbent_seed_std",
    "incumbent_r_dist",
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
# Per-trial quantities


def seed_std(success: Sequence[float]) -> float:
    """The standard deviation of the per-seed success over the seeds, ``ddof =`` :data:`SEED_STD_DDOF` (NaN for no
    seeds)."""
    values = np.asarray(list(success), dtype=float)
    return float(values.std(ddof=SEED_STD_DDOF)) if values.size > SEED_STD_DDOF else math.nan


def member_steps(trials: pd.DataFrame) -> pd.Series:
    """Per trial: ``len(seeds) × (end_step − start_step)`` of its phase (a resumed trial counts the full phase)."""
    seeds = trials["seeds"].map(len).astype(int)
    return (seeds * (trials["end_step"].astype(int) - trials["start_step"].astype(int))).astype(int)


def total_member_steps(trials: pd.DataFrame) -> int:
    """The member-steps of every COMPLETE trial of every phase."""
    return int(member_steps(trials).sum()) if len(trials) else 0


def batch_key(phase: int, worker: Any, train_seconds: Sequence[float]) -> tuple[int, str, float]:
    """The training batch a trial was part of: ``(phase, worker, train_seconds[0])``: the trials trained together
    share their batch's wall time (NaN for a trial without one)."""
    first = float(train_seconds[0]) if len(train_seconds) else math.nan
    return int(phase), "" if worker is None else str(worker), first


def _finite_or(value: Any, default: float) -> float:
    value = float(value) if value is not None else math.nan
    return value if math.isfinite(value) else default


def incumbent_key(phase: int, value: float, r_dist: float) -> tuple[int, float, float]:
    """What the incumbent maximises: the phase first (a later phase trains longer, so its configurations beat any
    earlier-phase value), then mean success, then mean R_dist (a NaN ranks last)."""
    return int(phase), _finite_or(value, -math.inf), _finite_or(r_dist, -math.inf)


def _ranking(trials: pd.DataFrame) -> pd.DataFrame:
    """``trials`` best first within the table: mean success, mean R_dist (both descending), then config index."""
    key = pd.DataFrame(
        {
            "v": trials["value"].map(lambda x: _finite_or(x, -math.inf)),
            "r": trials["r_dist_mean"].map(lambda x: _finite_or(x, -math.inf)),
            "c": trials["config_index"].astype(int),
        },
        index=trials.index,
    )
    order = key.sort_values(["v", "r", "c"], ascending=[False, False, True], kind="stable").index
    return trials.loc[order]


# ---------------------------------------------------------------------------------------------------------------------
# Best configuration per phase


def best_per_phase(trials: pd.DataFrame, axes: Sequence[str]) -> pd.DataFrame:
    """One row per phase with COMPLETE trials: its best configuration (mean success, ties by mean R_dist, then the
    lowest config index).

    Columns: ``phase``, ``start_step``, ``end_step``, ``configurations`` (COMPLETE configurations the phase trained),
    ``trial_number``, ``config_index``, one per axis, ``value`` (mean success), ``seed_std`` (ddof 0), ``r_dist_mean``,
    ``seeds`` (how many), ``member_steps`` (the phase's total)."""
    columns = [
        "phase",
        "start_step",
        "end_step",
        "configurations",
        "trial_number",
        "config_index",
        *axes,
        "value",
        "seed_std",
        "r_dist_mean",
        "seeds",
        "member_steps",
    ]
    rows = []
    for phase, group in trials.groupby("phase", sort=True):
        best = _ranking(group).iloc[0]
        rows.append(
            {
                "phase": int(phase),
                "start_step": int(best["start_step"]),
                "end_step": int(best["end_step"]),
                "configurations": int(group["config_index"].nunique()),
                "trial_number": int(best["trial_number"]),
                "config_index": int(best["config_index"]),
                **{axis: best[axis] for axis in axes},
                "value": float(best["value"]),
                "seed_std": seed_std(best["success"]),
                "r_dist_mean": float(best["r_dist_mean"]),
                "seeds": len(best["seeds"]),
                "member_steps": total_member_steps(group),
            }
        )
    return pd.DataFrame(rows, columns=columns)


# ---------------------------------------------------------------------------------------------------------------------
# Incumbent trajectory


def _completion_order(trials: pd.DataFrame) -> pd.DataFrame:
    """``trials`` in completion order (``datetime_complete``; ties and missing times by phase, then trial number)."""
    times = pd.to_datetime(trials["datetime_complete"])
    key = pd.DataFrame(
        {"missing": times.isna(), "t": times, "phase": trials["phase"], "n": trials["trial_number"]}, index=trials.index
    )
    order = key.sort_values(["missing", "t", "phase", "n"], kind="stable").index
    return trials.loc[order]


def incumbent_trajectory(trials: pd.DataFrame, axes: Sequence[str] = ()) -> pd.DataFrame:
    """After each COMPLETE trial, in completion order over all phases: the cumulative trials, member-steps and
    device-seconds, and the incumbent so far.

    The incumbent is the trial with the greatest :func:`incumbent_key` (phase, mean success, mean R_dist) among the
    trials completed so far; an equal key keeps the earlier incumbent. ``batch_seconds`` is what the row adds to
    ``cum_seconds``: its batch's ``train_seconds[0]`` if it is the first trial of its batch (:func:`batch_key`) to
    complete, else 0 (a NaN batch time adds 0). Columns: :data:`TRAJECTORY_COLUMNS`, then ``incumbent_<axis>``."""
    ordered = _completion_order(trials)
    steps = member_steps(ordered) if len(ordered) else pd.Series([], dtype=int)
    rows = []
    seen_batches: set[tuple[int, str, float]] = set()
    cum_steps, cum_seconds = 0, 0.0
    incumbent: pd.Series | None = None
    best_key: tuple[int, float, float] | None = None
    for k, (index, row) in enumerate(ordered.iterrows(), start=1):
        batch = batch_key(row["phase"], row["worker"], row["train_seconds"])
        added = 0.0
        if batch not in seen_batches:
            seen_batches.add(batch)
            added = batch[2] if math.isfinite(batch[2]) else 0.0
        cum_seconds += added
        cum_steps += int(steps.loc[index])
        key = incumbent_key(row["phase"], row["value"], row["r_dist_mean"])
        changed = best_key is None or key > best_key
        if changed:
            best_key, incumbent = key, row
        assert incumbent is not None
        rows.append(
            {
                "order": k,
                "datetime_complete": row["datetime_complete"],
                "phase": int(row["phase"]),
                "trial_number": int(row["trial_number"]),
                "config_index": int(row["config_index"]),
                "value": float(row["value"]),
                "seed_std": seed_std(row["success"]),
                "r_dist_mean": float(row["r_dist_mean"]),
                "member_steps": int(steps.loc[index]),
                "batch": f"{batch[0]}|{batch[1]}|{batch[2]!r}",
                "batch_seconds": added,
                "cum_trials": k,
                "cum_member_steps": cum_steps,
                "cum_seconds": cum_seconds,
                "incumbent_changed": bool(changed),
                "incumbent_phase": int(incumbent["phase"]),
                "incumbent_trial": int(incumbent["trial_number"]),
                "incumbent_config": int(incumbent["config_index"]),
                "incumbent_value": float(incumbent["value"]),
                "incumbent_seed_std": seed_std(incumbent["success"]),
                "incumbent_r_dist": float(incumbent["r_dist_mean"]),
                **{f"incumbent_{axis}": incumbent[axis] for axis in axes},
            }
        )
    return pd.DataFrame(rows, columns=[*TRAJECTORY_COLUMNS, *(f"incumbent_{axis}" for axis in axes)])


def trajectory_highlights(trajectory: pd.DataFrame) -> pd.DataFrame:
    """The trajectory's first and last rows and every row where the incumbent changed, in order."""
    if trajectory.empty:
        return trajectory
    keep = trajectory["incumbent_changed"].astype(bool).copy()
    keep.iloc[0] = True
    keep.iloc[-1] = True
    return trajectory[keep].reset_index(drop=True)


# ---------------------------------------------------------------------------------------------------------------------
# Comparison with a landscape


def compare_with_landscape(
    tuning: pd.DataFrame,
    landscape: pd.DataFrame,
    axes: Sequence[str],
    landscape_axes: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The tuning study's final incumbent next to the landscape's best configuration of its last phase with results.

    ``tuning`` and ``landscape`` are :func:`tuning_trials` tables. Returns a dict: ``landscape_phase``,
    ``landscape_phase_complete``, ``landscape_trial``, ``landscape_config``, ``landscape_value``,
    ``landscape_seed_std``, ``landscape_r_dist``, ``landscape_params``; the same for ``tuning_*`` (its final
    incumbent, :func:`incumbent_trajectory`'s last row); ``tuning_member_steps`` and ``landscape_member_steps`` (each
    over all phases), ``member_steps_ratio`` (tuning ÷ landscape), ``difference`` (tuning − landscape mean success),
    ``within_one_std`` (``|difference| ≤ landscape_seed_std``) and ``verdict`` (``within one seed-std``, ``better by
    more than one seed-std`` or ``worse by more than one seed-std``). Either table empty: a ``ValueError``."""
    if tuning.empty:
        raise ValueError("the tuning study has no COMPLETE trial yet")
    if landscape.empty:
        raise ValueError("the landscape has no COMPLETE trial yet")
    landscape_axes = list(axes if landscape_axes is None else landscape_axes)
    final = incumbent_trajectory(tuning, axes).iloc[-1]
    incumbent = tuning[
        (tuning["phase"] == final["incumbent_phase"]) & (tuning["trial_number"] == final["incumbent_trial"])
    ].iloc[0]
    last = int(landscape["phase"].max())
    best = _ranking(landscape[landscape["phase"] == last]).iloc[0]
    tuning_steps, landscape_steps = total_member_steps(tuning), total_member_steps(landscape)
    difference = float(incumbent["value"]) - float(best["value"])
    spread = seed_std(best["success"])
    within = bool(abs(difference) <= spread) if math.isfinite(spread) else False
    if within:
        verdict = "within one seed-std"
    else:
        verdict = "better by more than one seed-std" if difference > 0 else "worse by more than one seed-std"
    return {
        "landscape_phase": last,
        "landscape_phase_complete": bool(best["phase_complete"]),
        "landscape_trial": int(best["trial_number"]),
        "landscape_config": int(best["config_index"]),
        "landscape_value": float(best["value"]),
        "landscape_seed_std": spread,
        "landscape_r_dist": float(best["r_dist_mean"]),
        "landscape_params": {axis: best[axis] for axis in landscape_axes},
        "tuning_phase": int(incumbent["phase"]),
        "tuning_trial": int(incumbent["trial_number"]),
        "tuning_config": int(incumbent["config_index"]),
        "tuning_value": float(incumbent["value"]),
        "tuning_seed_std": seed_std(incumbent["success"]),
        "tuning_r_dist": float(incumbent["r_dist_mean"]),
        "tuning_params": {axis: incumbent[axis] for axis in axes},
        "tuning_member_steps": tuning_steps,
        "landscape_member_steps": landscape_steps,
        "member_steps_ratio": tuning_steps / landscape_steps if landscape_steps else math.nan,
        "difference": difference,
        "within_one_std": within,
        "verdict": verdict,
    }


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
