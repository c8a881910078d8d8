"""The computations of a tuning study's report on its table of COMPLETE trials
(:func:`~gcrl_hpo.analysis.tuning.tuning_trials`): per-trial quantities, each phase's best configuration, the
incumbent trajectory and the comparison with a landscape. Nothing here reads the storage, prints or writes files; the
conventions (seed spread, member-steps, device-seconds) are :mod:`gcrl_hpo.analysis.tuning`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "SEED_STD_DDOF",
    "TRAJECTORY_COLUMNS",
    "batch_key",
    "best_per_phase",
    "compare_with_landscape",
    "incumbent_key",
    "incumbent_trajectory",
    "member_steps",
    "seed_std",
    "total_member_steps",
    "trajectory_highlights",
]

#: The delta degrees of freedom of the per-seed standard deviation (0: population).
SEED_STD_DDOF = 0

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


def _trial_columns(row: pd.Series, steps: int, batch: tuple[int, str, float], added: float) -> dict[str, Any]:
    """A trajectory row's columns of the trial ``row`` itself: its identity, success, member-steps and batch."""
    return {
        "datetime_complete": row["datetime_complete"],
        "phase": int(row["phase"]),
        "trial_number": int(row["trial_number"]),
        "config_index": int(row["config_index"]),
        "value": float(row["value"]),
        "seed_std": seed_std(row["success"]),
        "r_dist_mean": float(row["r_dist_mean"]),
        "member_steps": steps,
        "batch": f"{batch[0]}|{batch[1]}|{batch[2]!r}",
        "batch_seconds": added,
    }


def _incumbent_columns(incumbent: pd.Series, changed: bool, axes: Sequence[str]) -> dict[str, Any]:
    """A trajectory row's columns of the incumbent so far (``changed``: this trial became it)."""
    return {
        "incumbent_changed": bool(changed),
        "incumbent_phase": int(incumbent["phase"]),
        "incumbent_trial": int(incumbent["trial_number"]),
        "incumbent_config": int(incumbent["config_index"]),
        "incumbent_value": float(incumbent["value"]),
        "incumbent_seed_std": seed_std(incumbent["success"]),
        "incumbent_r_dist": float(incumbent["r_dist_mean"]),
        **{f"incumbent_{axis}": incumbent[axis] for axis in axes},
    }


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
                **_trial_columns(row, int(steps.loc[index]), batch, added),
                "cum_trials": k,
                "cum_member_steps": cum_steps,
                "cum_seconds": cum_seconds,
                **_incumbent_columns(incumbent, changed, axes),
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
