"""Which builder makes which table, and :func:`analyze`: the landscapes read from the storage, the phase analysed
as T for each, and the tables built from them (:func:`build_table` for landscapes already loaded)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from optuna.storages import BaseStorage

from gcrl_hpo.analysis.loading import LandscapeData, load_landscape
from gcrl_hpo.analysis.stored_raw_arrays import RawArraySource, StoredRawArrays
from gcrl_hpo.analysis.tables.advantages import advantage_rank_table, normalization_table, wmax_table
from gcrl_hpo.analysis.tables.breadth import final_landscape_table
from gcrl_hpo.analysis.tables.core import TABLE_KEYS, Analysis, AnalysisOptions, Table, TableContext
from gcrl_hpo.analysis.tables.diagnostics import compact_diagnostics_table, phase_ess_table
from gcrl_hpo.analysis.tables.robustness import fanova_table, sampled_space_table, subsampling_table
from gcrl_hpo.analysis.tables.variance import phase_mobility_table, seed_variance_table
from gcrl_hpo.errors import GcrlHpoError

__all__ = ["BUILDERS", "analyze", "build_table", "resolve_table_keys"]

#: The builder of each table key.
BUILDERS: dict[str, Callable[[TableContext], Table]] = {
    "final_landscape": final_landscape_table,
    "compact_diagnostics": compact_diagnostics_table,
    "phase_ess": phase_ess_table,
    "advantage_rank": advantage_rank_table,
    "seed_variance": seed_variance_table,
    "phase_mobility": phase_mobility_table,
    "subsampling": subsampling_table,
    "wmax": wmax_table,
    "normalization": normalization_table,
    "sampled_space": sampled_space_table,
    "fanova": fanova_table,
}
#: The tables read from the raw arrays (they say so when no artifact store is given).
_RAW_ARRAY_TABLES: tuple[str, ...] = ("advantage_rank", "wmax", "normalization")


def resolve_table_keys(selection: Iterable[str] | None) -> list[str]:
    """Table keys from names or numbers (``["1", "fanova"]``); all tables for ``None``/empty. Unknown → error."""
    if not selection:
        return list(TABLE_KEYS)
    out = []
    for item in selection:
        text = str(item).strip()
        if text.isdigit() and 1 <= int(text) <= len(TABLE_KEYS):
            key = TABLE_KEYS[int(text) - 1]
        elif text in TABLE_KEYS:
            key = text
        else:
            raise GcrlHpoError(
                f"unknown table {text!r}: use a number 1–{len(TABLE_KEYS)} or one of {', '.join(TABLE_KEYS)}"
            )
        if key not in out:
            out.append(key)
    return [key for key in TABLE_KEYS if key in out]


def build_table(
    key: str, landscapes: list[LandscapeData], options: AnalysisOptions | None = None, raw: RawArraySource | None = None
) -> Table:
    """One table for already-loaded landscapes (see :func:`analyze`)."""
    options = options or AnalysisOptions()
    targets = {land.name: land.target_phase(options.phase)[0] for land in landscapes}
    return BUILDERS[key](TableContext(landscapes, targets, options, raw))


def analyze(
    storage: BaseStorage,
    names: Sequence[str],
    options: AnalysisOptions | None = None,
    *,
    artifact_store: Any | None = None,
    raw_arrays: RawArraySource | None = None,
    tables: Iterable[str] | None = None,
) -> Analysis:
    """Build the paper's tables for the landscapes ``names`` (one, or a suite) from the storage.

    Args:
        storage: the Optuna storage holding the phase studies.
        names: landscape names; duplicates are read once. Unknown names raise
            :class:`~gcrl_hpo.storage.schema.LandscapeNotFoundError` (a :class:`GcrlHpoError`).
        options: :class:`AnalysisOptions` (``phase`` picks T).
        artifact_store: the artifact store the raw arrays are read from (tables 4, 8, 9); ``None``: those tables
            say the raw arrays are missing.
        raw_arrays: a :data:`RawArraySource` to use instead of :class:`StoredRawArrays` (e.g. arrays in memory).
        tables: the table keys (or numbers) to build; all by default.

    Returns:
        :class:`Analysis` (nothing is printed or written).
    """
    options = options or AnalysisOptions()
    if options.phase is not None and options.phase < 1:
        raise GcrlHpoError(f"--phase {options.phase}: phases are numbered from 1")
    keys = resolve_table_keys(tables)
    unique = list(dict.fromkeys(names))
    if not unique:
        raise GcrlHpoError("name at least one landscape to analyse")
    timings: dict[str, float] = {}
    start = time.perf_counter()
    landscapes = [load_landscape(storage, name, options.diagnostics) for name in unique]
    timings["load"] = time.perf_counter() - start
    for land in landscapes:
        if options.phase is not None and options.phase > land.num_phases:
            raise GcrlHpoError(
                f"--phase {options.phase}: landscape {land.name!r} has phases 1–{land.num_phases}. Fix: pass a phase "
                "in that range, or leave --phase out (the last complete phase)"
            )
    targets, notes = {}, []
    for land in landscapes:
        targets[land.name], why = land.target_phase(options.phase)
        notes.extend(why)
        notes.extend(f"{land.name}: {w}" for w in land.warnings)
    stored = StoredRawArrays(storage, artifact_store) if raw_arrays is None else None
    ctx = TableContext(landscapes, targets, options, raw_arrays if raw_arrays is not None else stored)
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    built = {}
    # One BLAS thread: every matrix here is tiny (|C| ≈ 64), where BLAS threads only contend with each other.
    with threadpool_limits(1):
        for key in keys:
            start = time.perf_counter()
            built[key] = BUILDERS[key](ctx)
            timings[f"table {TABLE_KEYS.index(key) + 1} {key}"] = time.perf_counter() - start
    if artifact_store is None and raw_arrays is None:
        for key in _RAW_ARRAY_TABLES:
            if key in built and built[key].empty:
                built[key].missing.append("no artifact store given (--artifacts): the raw arrays cannot be read")
    if stored is not None and stored.problems:
        notes.extend(f"raw arrays: {problem}" for problem in stored.problems)
    return Analysis(landscapes=landscapes, targets=targets, tables=built, options=options, notes=notes, timings=timings)
