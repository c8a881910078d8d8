"""Tables 5 and 6, with a per-environment summary over the algorithms each.

* :func:`seed_variance_table` (table 5, ``seed_variance``): ν, the mean unbiased seed variance of the single-seed
  success over the configurations of T; the summary gives min, max and mean ν per environment;
* :func:`phase_mobility_table` (table 6, ``phase_mobility``): Jaccard overlap of adjacent complete phases' top-10 %
  sets and the drift of their centroids (min–max scaled over every swept axis); the summary averages algorithms.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from gcrl_hpo.analysis.loading import LandscapeData, per_seed_matrix
from gcrl_hpo.analysis.tables.core import Table, TableContext, make_table, no_target, partial_note
from gcrl_hpo.analysis.tables.formatting import (
    axes_caption,
    fmt,
    ident,
    ident_display,
    join_text,
    pinned_caption,
    sorted_landscapes,
    sorted_targets,
)
from gcrl_hpo.metrics.breadth import seed_variance
from gcrl_hpo.metrics.robustness import axis_unit_coordinates, centroid_drift, jaccard, top_set

__all__ = ["phase_mobility_table", "seed_variance_table"]


def _environment_summary(
    rows: list[dict[str, Any]], columns: Sequence[tuple[str, str, str, str]], digits: int
) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
    """The per-environment summary of ``rows`` and its display (``None, None`` without rows): the number of
    algorithms, and per ``(summary column, row column, aggregation, display label)`` of ``columns`` the aggregation
    (``"min"``, ``"max"``, ``"mean"``) of the row column over the environment's rows."""
    if not rows:
        return None, None
    grouped = pd.DataFrame(rows).groupby("environment")
    summary = pd.DataFrame(
        {
            "n_algorithms": grouped.size(),
            **{name: getattr(grouped[source], how)() for name, source, how, _ in columns},
        }
    ).reset_index()
    shown = pd.DataFrame(
        {
            "Environment": summary["environment"],
            "Algorithms": summary["n_algorithms"].astype(str),
            **{label: summary[name].map(lambda v: fmt(v, digits)) for name, _, _, label in columns},
        }
    )
    return summary, shown


# -- 5 -----------------------------------------------------------------------------------------------------------------


def seed_variance_table(ctx: TableContext) -> Table:
    """Table 5: one row per landscape with ≥ 2 seeds, and the per-environment summary."""
    rows, display, missing, notes = [], [], no_target(ctx), []
    for land, phase in sorted_targets(ctx.with_target()):
        results = land.phase_results(phase)
        success = per_seed_matrix(results["success"], f"{land.name} phase {phase} success")
        if success.shape[1] < 2:
            missing.append(f"{land.name}: seed variance needs ≥ 2 seeds (has {success.shape[1]})")
            continue
        var = seed_variance(success)
        rows.append(
            {
                **ident(land, phase),
                "n_configs": int(len(results)),
                "n_seeds": int(success.shape[1]),
                "mean_seed_variance": float(var.mean()),
                "max_seed_variance": float(var.max()),
            }
        )
        display.append(
            {
                **ident_display(land, phase),
                "Mean seed var. ν": fmt(var.mean(), 4),
                "Max σ²(λ)": fmt(var.max(), 4),
            }
        )
        notes.extend(partial_note(land, phase, len(results)))
    summary, summary_display = _environment_summary(
        rows,
        [
            ("min_mean_seed_variance", "mean_seed_variance", "min", "Min mean seed var."),
            ("max_mean_seed_variance", "mean_seed_variance", "max", "Max mean seed var."),
            ("mean_mean_seed_variance", "mean_seed_variance", "mean", "Mean seed var."),
        ],
        digits=4,
    )
    return make_table(
        "seed_variance",
        rows,
        display,
        summary=summary,
        summary_display=summary_display,
        missing=missing,
        notes=notes,
    )


# -- 6 -----------------------------------------------------------------------------------------------------------------


def _transition_mobility(land, a: int, b: int, fraction: float) -> tuple[int, float, float]:
    """Phases a → b over the configurations both hold: the top set's size, its Jaccard overlap and its centroid
    drift in u(λ) (every axis min–max scaled after log where the axis is log: (log η, α) for the paper's plane)."""
    ra, rb = land.phase_results(a), land.phase_results(b)
    common = sorted(set(ra["config_index"]) & set(rb["config_index"]))
    ra = ra.set_index("config_index").loc[common]
    rb = rb.set_index("config_index").loc[common]
    coords = axis_unit_coordinates(
        {axis.name: ra[axis.name].to_numpy(float) for axis in land.axes},
        log=[axis.name for axis in land.axes if axis.log],
    )
    top_a = top_set(ra["value"].to_numpy(float), fraction)
    top_b = top_set(rb["value"].to_numpy(float), fraction)
    return int(len(top_a)), jaccard(top_a, top_b), centroid_drift(coords, top_a, top_b)


def _adjacent_complete_pairs(land: LandscapeData) -> tuple[list[tuple[int, int]], list[str]]:
    """The adjacent phase pairs ``(t, t + 1)`` of ``land`` with both phases complete, and the transitions ``"t→t+1"``
    that lack one."""
    complete = [p.phase for p in land.phases if p.complete]
    pairs = [(t, t + 1) for t in complete if t + 1 in complete]
    absent = [f"{t}→{t + 1}" for t in range(1, land.num_phases) if (t, t + 1) not in pairs]
    return pairs, absent


def _mobility_row(
    land: LandscapeData, pairs: list[tuple[int, int]], fraction: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Table 6's row of ``land`` (frame row, display row): per transition of ``pairs`` the Jaccard overlap and the
    centroid drift, then their means."""
    row: dict[str, Any] = {**ident(land), "top_q": 0}
    shown: dict[str, Any] = ident_display(land)
    js, ds = [], []
    for a, b in pairs:
        top_q, j, d = _transition_mobility(land, a, b, fraction)
        row["top_q"] = top_q
        row[f"jaccard_{a}_{b}"] = j
        row[f"drift_{a}_{b}"] = d
        shown[f"J {a}→{b}"] = fmt(j, 3)
        shown[f"d {a}→{b}"] = fmt(d, 3)
        js.append(j)
        ds.append(d)
    row["mean_jaccard"] = float(np.mean(js))
    row["mean_drift"] = float(np.mean(ds))
    shown["Mean Jaccard"] = fmt(row["mean_jaccard"], 3)
    shown["Mean drift"] = fmt(row["mean_drift"], 3)
    return row, shown


def _mobility_caption(landscapes: Sequence[LandscapeData]) -> str:
    """What table 6's caption adds: how u(λ) scales a landscape with more axes, and the pinned axes."""
    extra = axes_caption(
        "For a landscape with more axes, u(λ) min–max scales every axis (log where it is sampled on a log scale): ",
        landscapes,
        scaled=True,
    )
    return join_text(extra, pinned_caption(landscapes))


def phase_mobility_table(ctx: TableContext) -> Table:
    """Table 6: one row per landscape with two adjacent complete phases, and the per-environment summary."""
    rows, display, missing = [], [], []
    fraction = ctx.options.top_fraction
    for land in sorted_landscapes(ctx.landscapes):
        pairs, absent = _adjacent_complete_pairs(land)
        if absent:
            missing.append(f"{land.name}: transitions {', '.join(absent)} need both phases complete")
        if not pairs:
            continue
        row, shown = _mobility_row(land, pairs, fraction)
        rows.append(row)
        display.append(shown)
    summary, summary_display = _environment_summary(
        rows,
        [
            ("mean_jaccard", "mean_jaccard", "mean", "Mean Jaccard overlap"),
            ("mean_drift", "mean_drift", "mean", "Mean centroid drift"),
        ],
        digits=3,
    )
    return make_table(
        "phase_mobility",
        rows,
        display,
        summary=summary,
        summary_display=summary_display,
        missing=missing,
        caption_extra=_mobility_caption(ctx.landscapes),
    )
