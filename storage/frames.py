"""A landscape's stored results as pandas frames: one row per (phase, configuration) or per (phase, configuration,
seed), read through :mod:`gcrl_hpo.storage.schema`'s records. The only module of the storage layer that imports pandas.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import pandas as pd
from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.storage.schema import (
    PARAM_NAMES,
    LandscapeRecord,
    PhaseRecord,
    TrialRecord,
    completed_trials_by_config,
    read_landscape,
    trial_record,
)

__all__ = ["member_table", "phase_table"]


_PHASE_COLUMNS = [
    "landscape",
    "phase",
    "study_name",
    "start_step",
    "end_step",
    "config_index",
    "trial_number",
    "learning_rate",
    "awr_temperature",
    "value",
    "r_dist_mean",
    "diverged_fraction",
    "seeds",
    "success",
    "r_dist",
    "diverged",
    "diverged_at",
    "steps",
    "train_seconds",
    "eval_seconds",
    "batch_members",
    "diagnostics_seconds",
    "diagnostics",
    "curves_artifact",
    "worker",
]
_MEMBER_COLUMNS = [
    "landscape",
    "phase",
    "config_index",
    "trial_number",
    "learning_rate",
    "awr_temperature",
    "seed",
    "success",
    "r_dist",
    "diverged",
    "diverged_at",
    "steps",
    "train_seconds",
    "eval_seconds",
]


def _extra_axes(record: LandscapeRecord) -> list[str]:
    """The landscape's axes beyond (η, α), in stored order (none for an (η, α) landscape or one without a spec)."""
    space = (record.spec or {}).get("search_space") or {}
    return [name for name in space if name not in PARAM_NAMES]


def _columns(base: list[str], extra: list[str]) -> list[str]:
    at = base.index("awr_temperature") + 1
    return [*base[:at], *extra, *base[at:]]


def _phase_results(
    storage: BaseStorage,
    landscape: str,
    phases: Iterable[int] | None,
    strict: bool,
    record: LandscapeRecord | None = None,
) -> list[tuple[PhaseRecord, TrialRecord]]:
    record = read_landscape(storage, landscape) if record is None else record
    wanted = None if phases is None else set(phases)
    out = []
    for phase in record.phases:
        if wanted is not None and phase.phase not in wanted:
            continue
        study_id = storage.get_study_id_from_name(phase.study_name)
        trials = storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.COMPLETE,))
        for trial in completed_trials_by_config(trials, f"study {phase.study_name!r}", strict).values():
            out.append((phase, trial_record(trial)))
    return out


def phase_table(
    storage: BaseStorage, landscape: str, phases: Iterable[int] | None = None, strict: bool = True
) -> pd.DataFrame:
    """One row per (phase, config_index) with a COMPLETE result: what analysis reads.

    Columns: ``landscape``, ``phase``, ``study_name``, ``start_step``, ``end_step``, ``config_index``,
    ``trial_number``, ``learning_rate`` (η), ``awr_temperature`` (α), one column per extra axis of a d-dimensional
    landscape (named as its param, in the spec's axis order; none for an (η, α) landscape), ``value`` (S̄_t(λ), mean
    success), ``r_dist_mean``, ``diverged_fraction``, then the per-seed tuples ``seeds``, ``success``, ``r_dist``,
    ``diverged``, ``diverged_at``,
    ``steps``, ``train_seconds``, ``eval_seconds``, and ``diagnostics`` (``{name: per-seed tuple}``) and ``worker``.
    Sorted by phase then configuration. ``phases`` restricts to some phases; ``strict`` is
    :func:`completed_configs`'.
    """
    record = read_landscape(storage, landscape)
    extra = _extra_axes(record)
    rows = []
    for phase, trial in _phase_results(storage, landscape, phases, strict, record):
        rows.append(
            {
                "landscape": landscape,
                "phase": phase.phase,
                "study_name": phase.study_name,
                "start_step": phase.start_step,
                "end_step": phase.end_step,
                "config_index": trial.config_index,
                "trial_number": trial.number,
                "learning_rate": trial.learning_rate,
                "awr_temperature": trial.awr_temperature,
                **{name: trial.params.get(name) for name in extra},
                "value": trial.value,
                "r_dist_mean": trial.mean_r_dist,
                "diverged_fraction": (sum(trial.diverged) / len(trial.diverged)) if trial.diverged else math.nan,
                "seeds": trial.seeds,
                "success": trial.success,
                "r_dist": trial.r_dist,
                "diverged": trial.diverged,
                "diverged_at": trial.diverged_at,
                "steps": trial.steps,
                "train_seconds": trial.train_seconds,
                "eval_seconds": trial.eval_seconds,
                "batch_members": trial.batch_members,
                "diagnostics_seconds": trial.diagnostics_seconds,
                "diagnostics": trial.diagnostics,
                "curves_artifact": trial.curves_artifact,
                "worker": trial.worker,
            }
        )
    table = pd.DataFrame(rows, columns=_columns(_PHASE_COLUMNS, extra))
    return table.sort_values(["phase", "config_index"], kind="stable").reset_index(drop=True)


def member_table(
    storage: BaseStorage, landscape: str, phases: Iterable[int] | None = None, strict: bool = True
) -> pd.DataFrame:
    """The long form of :func:`phase_table`: one row per (phase, config_index, seed) with that member's results.

    ``diverged_at`` is a nullable integer column (``<NA>``: the member did not diverge). Extra axes get a column
    each after ``awr_temperature``, as in :func:`phase_table`.
    """
    record = read_landscape(storage, landscape)
    extra = _extra_axes(record)
    rows = []
    for phase, trial in _phase_results(storage, landscape, phases, strict, record):
        for k, seed in enumerate(trial.seeds):
            rows.append(
                {
                    "landscape": landscape,
                    "phase": phase.phase,
                    "config_index": trial.config_index,
                    "trial_number": trial.number,
                    "learning_rate": trial.learning_rate,
                    "awr_temperature": trial.awr_temperature,
                    **{name: trial.params.get(name) for name in extra},
                    "seed": seed,
                    "success": trial.success[k],
                    "r_dist": trial.r_dist[k],
                    "diverged": trial.diverged[k],
                    "diverged_at": trial.diverged_at[k],
                    "steps": trial.steps[k],
                    "train_seconds": trial.train_seconds[k],
                    "eval_seconds": trial.eval_seconds[k],
                }
            )
    table = pd.DataFrame(rows, columns=_columns(_MEMBER_COLUMNS, extra))
    table["diverged_at"] = table["diverged_at"].astype("Int64")  # <NA>: did not diverge
    table["diverged"] = table["diverged"].astype(bool)
    return table.sort_values(["phase", "config_index", "seed"], kind="stable").reset_index(drop=True)
