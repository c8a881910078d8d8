"""Tables 7, 10 and 11: how robust the landscape's conclusions are to the sample of configurations and how the
success depends on the hyperparameters.

* :func:`subsampling_table` (table 7, ``subsampling``): agreement of close algorithm pairs of one environment on
  configuration subsamples of size q;
* :func:`sampled_space_table` (table 10, ``sampled_space``): R² of the log-linear fits with bootstrap margins and
  random-forest partial-dependence ranges, on (log η, log α) or per axis of a d-dimensional landscape;
* :func:`fanova_table` (table 11, ``fanova``): fANOVA importances per phase, the interaction mass, the cosine
  distance to the previous phase's importance vector (and, d-dimensional, the pairwise interactions).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.analysis.tables.core import Table, TableContext, make_table, no_target, partial_note
from gcrl_hpo.analysis.tables.formatting import (
    axes_caption,
    axes_text,
    d_dimensional,
    fmt,
    fmt_pm,
    ident,
    ident_display,
    join_text,
    pinned_caption,
    sorted_landscapes,
    sorted_targets,
)
from gcrl_hpo.metrics.robustness import (
    axis_partial_dependence,
    axis_r2,
    cosine_distance,
    fanova_decomposition,
    fanova_importances,
    log_linear_r2,
    partial_dependence_ranges,
    subsampling_stability,
)
from gcrl_hpo.storage.schema import PARAM_NAMES

__all__ = ["fanova_table", "sampled_space_table", "subsampling_table"]

#: A table row as built: (frame row, display row).
_Row = tuple[dict[str, Any], dict[str, Any]]


# -- 7 -----------------------------------------------------------------------------------------------------------------


def _targets_by_environment(ctx: TableContext) -> dict[str, list[tuple[LandscapeData, int]]]:
    """The landscapes with a target phase, with it, grouped by environment (in the targets' order)."""
    by_env: dict[str, list[tuple[LandscapeData, int]]] = {}
    for land, phase in sorted_targets(ctx.with_target()):
        by_env.setdefault(land.environment, []).append((land, phase))
    return by_env


def _labelled_series(members: list[tuple[LandscapeData, int]]) -> dict[str, pd.Series]:
    """Each member's success per configuration at its phase, by its algorithm (by its landscape name where the
    environment has that algorithm more than once)."""
    series = {}
    for land, phase in members:
        label = land.algorithm if sum(m[0].algorithm == land.algorithm for m in members) == 1 else land.name
        series[label] = land.phase_results(phase).set_index("config_index")["value"]
    return series


def _close_pair_rows(env: str, result: pd.DataFrame, sizes: list[int], n_configs: int) -> list[_Row]:
    """Table 7's rows of ``env``: one per close pair of ``result`` with its agreement at each subsample size."""
    built: list[_Row] = []
    for (better, worse), group in result.groupby(["better", "worse"], sort=False):
        agreement = dict(zip(group["q"], group["agreement"], strict=True))
        row = {
            "environment": env,
            "better": better,
            "worse": worse,
            "full_gap": float(group["full_gap"].iloc[0]),
            "n_configs": n_configs,
            **{f"agreement_q{q}": agreement.get(q, math.nan) for q in sizes},
        }
        shown = {
            "Environment": env,
            "Close pair": f"{better} > {worse}",
            **{f"Agreement at {q} configs": f"{agreement[q]:.1f}%" for q in sizes},
        }
        built.append((row, shown))
    return built


def _subsampling_environment(
    ctx: TableContext, env: str, members: list[tuple[LandscapeData, int]]
) -> tuple[list[_Row], list[str], list[str]]:
    """Table 7's rows of one environment with ≥ 2 algorithms, its missing items and its notes."""
    missing, notes = [], []
    series = _labelled_series(members)
    common = sorted(set.intersection(*(set(s.index) for s in series.values())))
    phases = {phase for _, phase in members}
    if len(phases) > 1:
        notes.append(f"{env}: the algorithms are compared at different phases {sorted(phases)}")
    sizes = [q for q in ctx.options.subsample_sizes if q <= len(common)]
    skipped = [q for q in ctx.options.subsample_sizes if q > len(common)]
    if skipped:
        missing.append(f"{env}: subsample sizes {skipped} exceed the {len(common)} shared configurations")
    if not sizes or len(common) < 2:
        return [], missing, notes
    matched = {name: s.loc[common].to_numpy(float) for name, s in series.items()}
    result = subsampling_stability(
        matched, sizes=sizes, n_boot=ctx.options.subsample_boot, seed=ctx.options.subsample_seed, close_only=True
    )
    if result.empty:
        notes.append(f"{env}: every pair agrees in 100 % of subsamples at every q (no close pair)")
        return [], missing, notes
    return _close_pair_rows(env, result, sizes, len(common)), missing, notes


def subsampling_table(ctx: TableContext) -> Table:
    """Table 7: one row per close algorithm pair of an environment (below 100 % agreement at some q)."""
    rows, display, missing, notes = [], [], no_target(ctx), []
    by_env = _targets_by_environment(ctx)
    if not by_env:
        return make_table("subsampling", rows, display, missing=missing)
    for env, members in by_env.items():
        if len(members) < 2:
            missing.append(f"{env}: subsampling stability compares ≥ 2 algorithms on one environment (has 1)")
            continue
        built, env_missing, env_notes = _subsampling_environment(ctx, env, members)
        rows.extend(row for row, _ in built)
        display.extend(shown for _, shown in built)
        missing.extend(env_missing)
        notes.extend(env_notes)
    return make_table("subsampling", rows, display, missing=missing, notes=notes)


# -- 10 ----------------------------------------------------------------------------------------------------------------


def sampled_space_table(ctx: TableContext) -> Table:
    """Table 10: one row per landscape with ≥ 4 configurations (with a positive η and α where swept) in T."""
    rows, display, missing, notes = [], [], no_target(ctx), []
    for land, phase in sorted_targets(ctx.with_target()):
        results = land.phase_results(phase)
        # Only a swept η or α is fitted on its log (a pinned one is no predictor, whatever its value).
        swept = [name for name in PARAM_NAMES if name in land.axis_names]
        keep = np.ones(len(results), dtype=bool)
        for name in swept:
            keep &= results[name].to_numpy(float) > 0
        positive = results[keep]
        if len(positive) < len(results):
            notes.append(f"{land.name}: {len(results) - len(positive)} configurations with α = 0 left out (log α)")
        if len(positive) < 4:
            missing.append(f"{land.name}: the R² and PD fits need ≥ 4 configurations (has {len(positive)})")
            continue
        row, shown = (_sampled_space_plane if land.plane else _sampled_space_axes)(ctx, land, phase, positive)
        rows.append(row)
        display.append(shown)
        notes.extend(partial_note(land, phase, len(results)))
    targets = [land for land, _ in ctx.with_target()]
    extra = axes_caption(
        "A landscape with more axes has one R² per axis (each axis standardised, on its log where it is sampled on "
        "a log scale; α on its log as above), R²_main over all axes and R²_full with every pairwise product, and a PD "
        "range per axis from one forest over all axes: ",
        targets,
    )
    extra = join_text(extra, pinned_caption(targets))
    return make_table("sampled_space", rows, display, missing=missing, notes=notes, caption_extra=extra)


def _sampled_space_plane(ctx: TableContext, land: LandscapeData, phase: int, rows_in: pd.DataFrame) -> _Row:
    """Table 10's row of an (η, α) landscape: R²_η, R²_α, R²_main, R²_full; the PD ranges of η and α."""
    opts = ctx.options
    eta = rows_in["learning_rate"].to_numpy(float)
    alpha = rows_in["awr_temperature"].to_numpy(float)
    success = rows_in["value"].to_numpy(float)
    r2 = log_linear_r2(eta, alpha, success, n_boot=opts.r2_boot, seed=opts.seed)
    pd_result = partial_dependence_ranges(
        eta, alpha, success, n_trees=opts.n_trees, grid_points=opts.pd_grid, seed=opts.seed, n_jobs=opts.n_jobs
    )
    row = {**ident(land, phase), "n_configs": len(rows_in)}
    for model in ("eta", "alpha", "main", "full"):
        row[f"r2_{model}"] = r2[model].r2
        row[f"r2_{model}_margin"] = r2[model].margin
    row["pd_range_eta"] = pd_result.eta_range
    row["pd_range_alpha"] = pd_result.alpha_range
    shown = {
        **ident_display(land, phase),
        "R²_η": fmt_pm(r2["eta"].r2, r2["eta"].margin),
        "R²_α": fmt_pm(r2["alpha"].r2, r2["alpha"].margin),
        "R²_main": fmt_pm(r2["main"].r2, r2["main"].margin),
        "R²_full": fmt_pm(r2["full"].r2, r2["full"].margin),
        "PD range η": fmt(pd_result.eta_range, 3),
        "PD range α": fmt(pd_result.alpha_range, 3),
    }
    return row, shown


def _r2_key(name: str) -> str:
    """The frame's name of an axis in table 10 (``eta`` and ``alpha`` as the (η, α) table has them)."""
    return {"learning_rate": "eta", "awr_temperature": "alpha"}.get(name, name)


def _regression_log(land: LandscapeData) -> list[str]:
    """The axes table 10 fits on their log: η and α (the paper's log η, log α) and every extra axis sampled on a log
    scale."""
    return [axis.name for axis in land.axes if axis.log or axis.name == "awr_temperature"]


def _sampled_space_axes(ctx: TableContext, land: LandscapeData, phase: int, rows_in: pd.DataFrame) -> _Row:
    """Table 10's row of a d-dimensional landscape: R² per axis, main and full; a PD range per axis."""
    opts = ctx.options
    columns = {axis.name: rows_in[axis.name].to_numpy(float) for axis in land.axes}
    success = rows_in["value"].to_numpy(float)
    log = _regression_log(land)
    r2 = axis_r2(columns, success, log=log, n_boot=opts.r2_boot, seed=opts.seed)
    pd_result = axis_partial_dependence(
        columns, success, log=log, n_trees=opts.n_trees, grid_points=opts.pd_grid, seed=opts.seed, n_jobs=opts.n_jobs
    )
    row = {**ident(land, phase), "n_configs": len(rows_in)}
    shown = ident_display(land, phase)
    for model in [*columns, "main", "full"]:
        key = _r2_key(model)
        row[f"r2_{key}"] = r2[model].r2
        row[f"r2_{key}_margin"] = r2[model].margin
        label = model if model in ("main", "full") else land.axis(model).label
        shown[f"R²_{label}"] = fmt_pm(r2[model].r2, r2[model].margin)
    for axis in land.axes:
        row[f"pd_range_{_r2_key(axis.name)}"] = pd_result.ranges[axis.name]
        shown[f"PD range {axis.label}"] = fmt(pd_result.ranges[axis.name], 3)
    return row, shown


# -- 11 ----------------------------------------------------------------------------------------------------------------


def _fanova_landscape(ctx: TableContext, land: LandscapeData) -> tuple[list[_Row], list[str], list[str], list[float]]:
    """Table 11's rows of one landscape (one per phase with differing success), its missing items, its partial-phase
    notes and the finite cosine distances between adjacent phases."""
    built: list[_Row] = []
    missing, partial, distances = [], [], []
    previous: dict[str, float] | None = None
    for phase in land.phases_with_results():
        results = land.phase_results(phase)
        values = results["value"].to_numpy(float)
        if len(results) < 2 or np.ptp(values) == 0:
            missing.append(f"{land.name} phase {phase}: fANOVA needs ≥ 2 configurations with differing success")
            previous = None
            continue
        build = _fanova_plane if land.plane else _fanova_axes
        try:
            row, shown, vector = build(ctx, land, phase, results, values, previous)
        except (ValueError, RuntimeError, ZeroDivisionError) as err:
            missing.append(f"{land.name} phase {phase}: fANOVA failed ({err})")
            previous = None
            continue
        if math.isfinite(row["cosine_to_previous"]):
            distances.append(row["cosine_to_previous"])
        partial.extend(partial_note(land, phase, len(results)))
        built.append((row, shown))
        previous = vector
    return built, missing, partial, distances


def _adjacent_cosine_summary(land: LandscapeData, distances: list[float]) -> _Row:
    """Table 11's summary row of one landscape: the mean and max cosine distance between adjacent phases."""
    row = {
        **ident(land),
        "mean_adjacent_cosine": float(np.mean(distances)),
        "max_adjacent_cosine": max(distances),
    }
    shown = {
        **ident_display(land),
        "Mean adjacent cos. dist.": fmt(np.mean(distances), 3),
        "Max adjacent cos. dist.": fmt(max(distances), 3),
    }
    return row, shown


def fanova_table(ctx: TableContext) -> Table:
    """Table 11: one row per landscape and phase with differing success; the summary has each landscape's mean and
    max cosine distance between adjacent phases."""
    rows, display, missing, partial = [], [], [], []
    summary_rows, summary_display = [], []
    for land in sorted_landscapes(ctx.landscapes):
        built, land_missing, land_partial, distances = _fanova_landscape(ctx, land)
        rows.extend(row for row, _ in built)
        display.extend(shown for _, shown in built)
        missing.extend(land_missing)
        partial.extend(land_partial)
        if distances:
            summary_row, summary_shown = _adjacent_cosine_summary(land, distances)
            summary_rows.append(summary_row)
            summary_display.append(summary_shown)
    return make_table(
        "fanova",
        rows,
        display,
        summary=pd.DataFrame(summary_rows) if summary_rows else None,
        summary_display=pd.DataFrame(summary_display) if summary_display else None,
        missing=missing,
        notes=_fanova_notes(ctx.landscapes, rows) + partial,
        caption_extra=_fanova_caption(ctx.landscapes),
    )


def _fanova_notes(lands: Sequence[LandscapeData], rows: list[dict]) -> list[str]:
    """Table 11's notes: the scale of each axis fANOVA decomposes over."""
    if not rows:
        return []
    done = {row["landscape"] for row in rows}
    plane = [land for land in lands if land.name in done and land.plane]
    notes = ["fANOVA over (log₁₀ η, α): the design samples η on a log scale"] if plane else []
    for land in lands:
        if land.name in done and not land.plane:
            notes.append(f"{land.name}: fANOVA over ({axes_text(land.axes, scaled=True)}), each on its design scale")
    return notes


def _fanova_caption(lands: Sequence[LandscapeData]) -> str:
    """What table 11's caption adds: the d-dimensional columns (where a landscape has them) and the pinned axes."""
    if not d_dimensional(lands):
        return pinned_caption(lands)
    return join_text(
        "A landscape with more axes gets the main effect of every axis, the pure pairwise interactions V_kl/V of the "
        "same forest (the frame has each pair; shown: their sum and the largest), interaction = 1 − Σ main effects as "
        "above, and the cosine distance over the vector of main effects, pairs and the higher-order rest.",
        pinned_caption(lands),
    )


def _fanova_plane(
    ctx: TableContext,
    land: LandscapeData,
    phase: int,
    results: pd.DataFrame,
    values: np.ndarray,
    previous: dict[str, float] | None,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, float]]:
    """Table 11's row of an (η, α) landscape: the main effects of η and α and the interaction mass."""
    params = results[list(PARAM_NAMES)].reset_index(drop=True)
    importances = fanova_importances(params, values, seed=ctx.options.seed, normalize=False)
    interaction = max(0.0, 1.0 - sum(importances.values()))
    # The whole importance vector: both main effects and the interaction mass.
    vector = {**importances, "interaction": interaction}
    distance = math.nan if previous is None else cosine_distance(previous, vector)
    row = {
        **ident(land, phase),
        "n_configs": len(results),
        **{f"importance_{name}": importances[name] for name in PARAM_NAMES},
        "interaction": interaction,
        "cosine_to_previous": distance,
    }
    shown = {
        **ident_display(land, phase),
        "Importance η": fmt(importances["learning_rate"], 3),
        "Importance α": fmt(importances["awr_temperature"], 3),
        "Interaction": fmt(interaction, 3),
        "Cos. dist. to previous": fmt(distance, 3),
    }
    return row, shown, vector


def _fanova_axes(
    ctx: TableContext,
    land: LandscapeData,
    phase: int,
    results: pd.DataFrame,
    values: np.ndarray,
    previous: dict[str, float] | None,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, float]]:
    """Table 11's row of a d-dimensional landscape: main effects and pairwise interactions of every axis."""
    params = results[list(land.axis_names)].reset_index(drop=True)
    log = [axis.name for axis in land.axes if axis.log]
    result = fanova_decomposition(params, values, seed=ctx.options.seed, log_params=log)
    vector = result.vector()
    distance = math.nan if previous is None else cosine_distance(previous, vector)
    row = {
        **ident(land, phase),
        "n_configs": len(results),
        **{f"importance_{name}": value for name, value in result.main.items()},
        "interaction": result.interaction,
        "pairwise": result.pairwise,
        "higher_order": result.higher_order,
        **{f"interaction_{a}__{b}": value for (a, b), value in result.pairs.items()},
        "cosine_to_previous": distance,
    }
    top = max(result.pairs.items(), key=lambda item: item[1]) if result.pairs else None
    shown = {
        **ident_display(land, phase),
        **{f"Importance {land.axis(name).label}": fmt(value, 3) for name, value in result.main.items()},
        "Pairwise": fmt(result.pairwise, 3),
        "Top pair": "–" if top is None else f"{land.axis(top[0][0]).label}×{land.axis(top[0][1]).label} {top[1]:.3f}",
        "Interaction": fmt(result.interaction, 3),
        "Cos. dist. to previous": fmt(distance, 3),
    }
    return row, shown, vector
