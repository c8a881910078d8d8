"""The tidy results of landscapes: one row per (landscape, phase, configuration, seed), for pandas, R or a spreadsheet.

:func:`load_results` (also ``gcrl_hpo.load_results``) reads landscapes from the storage with
:func:`~gcrl_hpo.analysis.loading.load_landscape` and returns a :class:`pandas.DataFrame` with the columns of
:data:`RESULT_COLUMNS` — ``landscape``, ``agent``, ``extractor`` (``awr`` or ``ddpgbc``), ``dataset``, ``phase``,
``config_index``, ``seed``, ``learning_rate`` (η), ``awr_temperature`` (α), ``success``, ``r_dist``, ``diverged``,
``steps``, ``trial_number``, then ``diverged_at`` (nullable integer), ``start_step``, ``end_step``, ``train_seconds``
(the wall seconds of the batch the member trained in, the same on every member of the batch: do not sum it over
members), ``member_train_seconds`` (``train_seconds`` ÷ the batch's members: sums to the training time; NaN for trials
stored before batches recorded their size), ``eval_seconds`` and ``diagnostics_source`` (``trial``, ``recomputed`` or
empty) — then, for a d-dimensional landscape, one column per axis beyond η and α, pinned ones included (by its name:
``expectile``, ``batch_size``, …; NaN in the rows of a landscape without that axis), followed by one column per
diagnostic, by its name (``fr_auc``, ``gap``, ``mrr``, ``ess``, ``top5``, ``saturation``, ``train_ess``,
``train_ess_256``, …; NaN where a seed has none, and ESS, Top-5 and saturation NaN throughout a DDPG+BC landscape, to
which they do not apply). Only COMPLETE trials count (a configuration's one result per phase); rows are sorted by
landscape, phase, configuration and seed.
:func:`write_results` writes the frame as CSV or Parquet (by the file's suffix); ``gcrl-hpo export`` is the command.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.axes import Axis
from gcrl_hpo.analysis.loading import LandscapeData, load_landscape
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES, LEVEL_DIAGNOSTIC_NAMES, TRAINING_DIAGNOSTIC_NAMES

__all__ = ["EXPORT_FORMATS", "RESULT_COLUMNS", "load_results", "results_frame", "write_results"]

#: The leading columns of the tidy frame, in order (the diagnostics follow, by name).
RESULT_COLUMNS: tuple[str, ...] = (
    "landscape",
    "agent",
    "extractor",
    "dataset",
    "phase",
    "config_index",
    "seed",
    "learning_rate",
    "awr_temperature",
    "success",
    "r_dist",
    "diverged",
    "steps",
    "trial_number",
    "diverged_at",
    "start_step",
    "end_step",
    "train_seconds",
    "member_train_seconds",
    "eval_seconds",
    "diagnostics_source",
)
#: File suffixes :func:`write_results` writes.
EXPORT_FORMATS: tuple[str, ...] = (".csv", ".parquet")


def _member_share(train_seconds: float, batch_members: Any) -> float:
    """A member's share of its batch's training seconds (NaN for a trial stored without its batch size)."""
    if batch_members is None or batch_members != batch_members or int(batch_members) < 1:
        return math.nan
    return float(train_seconds) / int(batch_members)


def _diagnostic_columns(names: set[str]) -> list[str]:
    known = [n for n in (*DIAGNOSTIC_NAMES, *LEVEL_DIAGNOSTIC_NAMES, *TRAINING_DIAGNOSTIC_NAMES) if n in names]
    return known + sorted(names - set(known))


def _extra_space_axes(land: LandscapeData) -> list[Axis]:
    return [axis for axis in land.space_axes if axis.name not in ("learning_rate", "awr_temperature")]


def _member_row(land: LandscapeData, result: pd.Series, k: int, seed: Any, own: list[str]) -> dict[str, Any]:
    """The tidy row of seed ``k`` (``seed``) of one stored result of ``land``: the leading columns, the landscape's
    own extra axes ``own`` and the member's diagnostics (NaN where it has none)."""
    at = result["diverged_at"][k] if k < len(result["diverged_at"]) else None
    row = {
        "landscape": land.name,
        "agent": land.agent,
        "extractor": land.extractor,
        "dataset": land.dataset,
        "phase": int(result["phase"]),
        "config_index": int(result["config_index"]),
        "seed": int(seed),
        "learning_rate": float(result["learning_rate"]),
        "awr_temperature": float(result["awr_temperature"]),
        "success": float(result["success"][k]),
        "r_dist": float(result["r_dist"][k]),
        "diverged": bool(result["diverged"][k]),
        "steps": int(result["steps"][k]),
        "trial_number": int(result["trial_number"]),
        "diverged_at": at,
        "start_step": result["start_step"],
        "end_step": result["end_step"],
        "train_seconds": float(result["train_seconds"][k]),
        "member_train_seconds": _member_share(result["train_seconds"][k], result.get("batch_members")),
        "eval_seconds": float(result["eval_seconds"][k]),
        "diagnostics_source": result.get("diagnostics_source") or "",
        **{name: float(result[name]) for name in own},
    }
    for name, values in (result["diagnostics"] or {}).items():
        row[name] = float(values[k]) if k < len(values) else math.nan
    return row


def _typed_frame(rows: list[dict[str, Any]], columns: list[str]) -> pd.DataFrame:
    """``rows`` as a frame of ``columns`` with the tidy dtypes, sorted by landscape, phase, configuration and seed."""
    frame = pd.DataFrame(rows, columns=columns)
    for name in ("phase", "config_index", "seed", "steps", "trial_number"):
        frame[name] = frame[name].astype("int64")
    for name in ("diverged_at", "start_step", "end_step"):
        frame[name] = frame[name].astype("Int64")  # <NA>: did not diverge / not recorded
    frame["diverged"] = frame["diverged"].astype(bool)
    for name in columns[len(RESULT_COLUMNS) :]:
        frame[name] = frame[name].astype(float)
    frame = frame.sort_values(["landscape", "phase", "config_index", "seed"], kind="stable")
    return frame.reset_index(drop=True)


def results_frame(landscapes: Sequence[LandscapeData]) -> pd.DataFrame:
    """The tidy frame (see the module docstring) of landscapes already loaded."""
    rows: list[dict[str, Any]] = []
    names: set[str] = set()
    # Every axis beyond η and α, pinned ones included (a row is the whole configuration).
    axes = list(dict.fromkeys(axis.name for land in landscapes for axis in _extra_space_axes(land)))
    for land in landscapes:
        own = [axis.name for axis in _extra_space_axes(land)]
        for _, result in land.results.iterrows():
            names.update(result["diagnostics"] or {})
            rows.extend(_member_row(land, result, k, seed, own) for k, seed in enumerate(result["seeds"]))
    return _typed_frame(rows, [*RESULT_COLUMNS, *axes, *_diagnostic_columns(names)])


def load_results(storage: Any, landscape: str | Sequence[str], diagnostics: str = "auto") -> pd.DataFrame:
    """One row per (landscape, phase, configuration, seed) of the COMPLETE trials of ``landscape``.

    Args:
        storage: an Optuna storage, or a storage URL / SQLite path, or ``None`` for the default (``--storage``'s
            resolution: ``$GCRL_HPO_STORAGE``, else ``gcrl-hpo-data/gcrl_hpo.db``); a URL is opened without creating
            anything.
        landscape: a landscape name, or several (their rows are concatenated).
        diagnostics: ``"auto"`` (recomputed by ``gcrl-hpo diagnose`` where present, else trial-time), ``"trial"`` or
            ``"recomputed"`` (as :class:`~gcrl_hpo.analysis.tables.AnalysisOptions`).

    Returns:
        The tidy :class:`pandas.DataFrame` of the module docstring.
    """
    if storage is None or isinstance(storage, (str, Path)):
        from gcrl_hpo.storage.rdb import open_storage

        storage = open_storage(None if storage is None else str(storage), create=False)
    names = [landscape] if isinstance(landscape, str) else list(dict.fromkeys(landscape))
    if not names:
        raise GcrlHpoError("name at least one landscape to export")
    return results_frame([load_landscape(storage, name, diagnostics) for name in names])


def write_results(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write ``frame`` to ``path``: ``.csv`` (text, NaN as empty) or ``.parquet`` (typed, with pyarrow).

    The folder is created. Raises :class:`GcrlHpoError` for another suffix or a path that cannot be written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_FORMATS:
        raise GcrlHpoError(f"--out {path}: write a .csv or a .parquet file (by its suffix), not {suffix or 'none'!r}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if suffix == ".csv":
            frame.to_csv(path, index=False)
        else:
            frame.to_parquet(path, index=False, engine="pyarrow")
    except OSError as err:
        raise GcrlHpoError(f"cannot write {path}: {err}. Fix: pass a writable --out path") from None
    return path
