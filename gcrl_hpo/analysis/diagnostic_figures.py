"""The diagnostic figures: how the extraction diagnostics relate to success, and the score geometry behind them.

* :func:`diagnostic_scatter_figure` — per environment, one panel per diagnostic (:data:`SCATTER_DIAGNOSTICS` by
  default): the per-configuration diagnostic D̃(λ) (seed mean) against the seed-mean success S̄_T(λ), coloured by
  algorithm, with the pooled linear trend and the pooled Pearson r.
* :func:`score_geometry_figure` — hexbin density of the state–goal score against the goal distance over the
  n × n state–goal cross-product of a validation batch, one panel per phase (``gcrl-hpo diagnose`` computes it,
  :mod:`gcrl_hpo.analysis.score_geometry`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.lines import Line2D

from gcrl_hpo.analysis.figure_common import FigureResult, new_figure
from gcrl_hpo.analysis.loading import LandscapeData, diagnostic_matrix
from gcrl_hpo.analysis.tables import DIAGNOSTIC_LABELS
from gcrl_hpo.metrics.diagnostic_names import AWR_ONLY_DIAGNOSTICS
from gcrl_hpo.metrics.robustness import pearson

__all__ = ["SCATTER_DIAGNOSTICS", "diagnostic_scatter_figure", "score_geometry_figure"]

#: The diagnostics of the scatter figure (the five columns of the compact diagnostic table).
SCATTER_DIAGNOSTICS: tuple[str, ...] = ("fr_auc", "gap", "mrr", "ess", "top5")


def diagnostic_scatter_figure(
    members: Sequence[tuple[LandscapeData, int]], diagnostics: Sequence[str] = SCATTER_DIAGNOSTICS
) -> FigureResult:
    """Success against each diagnostic per configuration, pooled over the landscapes of ``members``.

    Args:
        members: ``(landscape, phase T)`` pairs, normally every algorithm of one environment.
        diagnostics: the per-seed diagnostics to plot (default the compact table's five).

    Returns:
        :class:`~gcrl_hpo.analysis.figure_common.FigureResult` with
        ``stats = {f"r_{name}": pooled Pearson r, f"p_{name}": its p}``.
    """
    points, missing = _scatter_points(members, diagnostics)
    drawable = [name for name in diagnostics if points[name]]
    if not drawable:
        return FigureResult(None, missing)
    # A grid of at most three columns (two rows for the default five diagnostics: it fits a paper's column).
    columns = min(3, len(drawable))
    rows_count = math.ceil(len(drawable) / columns)
    figure = new_figure(2.3 * columns, 2.2 * rows_count + 0.6)
    grid_axes = figure.subplots(rows_count, columns, squeeze=False, sharey=True)
    axes = list(grid_axes.reshape(-1)[: len(drawable)])
    for spare in grid_axes.reshape(-1)[len(drawable) :]:
        spare.set_axis_off()
    colors: dict[str, str] = {}
    stats: dict[str, float] = {}
    for ax, name in zip(axes, drawable, strict=True):
        stats[f"r_{name}"], stats[f"p_{name}"] = _scatter_panel(ax, name, points[name], colors)
    for row in grid_axes:
        row[0].set_ylabel("success S̄_T(λ)", fontsize=8)
    handles = [Line2D([], [], marker="o", color=c, linestyle="", label=label) for label, c in colors.items()]
    figure.legend(handles=handles, loc="outside lower center", ncol=max(1, len(handles)), fontsize=8, frameon=False)
    environments = sorted({land.environment for land, _ in members})
    figure.suptitle(f"{', '.join(environments)}: success vs. diagnostics per configuration", fontsize=10)
    return FigureResult(figure, missing, stats, _scatter_caption(members, drawable))


_PALETTE = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray"]


def _scatter_points(members, diagnostics: Sequence[str]) -> tuple[dict[str, list], list[str]]:
    """Per diagnostic, ``(algorithm, D̃(λ), success)`` per landscape where it applies and is stored; what is not."""
    missing: list[str] = []
    points: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {name: [] for name in diagnostics}
    for land, phase in members:
        rows = land.phase_results(phase)
        for name in diagnostics:
            if not land.has_value:
                continue  # GCBC: no value, no diagnostic (the caption says so)
            if name in AWR_ONLY_DIAGNOSTICS and not land.awr:
                continue  # ESS, Top-5, Sat: not applicable to a DDPG+BC landscape (the caption says so)
            values, has = diagnostic_matrix(rows, name)
            if not has.any():
                missing.append(f"{land.name} phase {phase}: no per-seed diagnostic {name!r}")
                continue
            per_config = np.nanmean(values[has], axis=1)  # D̃(λ): mean over the evaluated seeds
            points[name].append((land.algorithm, per_config, rows["value"].to_numpy(float)[has]))
    return points, missing


def _scatter_panel(ax, name: str, points: list, colors: dict[str, str]) -> tuple[float, float]:
    """One diagnostic's panel: every landscape's configurations (a colour per algorithm, kept in ``colors``), the
    pooled least-squares line; returns the pooled Pearson r and its p."""
    xs, ys = [], []
    for label, x, y in points:
        color = colors.setdefault(label, _PALETTE[len(colors) % len(_PALETTE)])
        ax.scatter(x, y, s=12, c=color, alpha=0.75, linewidths=0, label=label)
        xs.append(x)
        ys.append(y)
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    r, p = pearson(x_all, y_all)
    if math.isfinite(r):
        slope, intercept = np.polyfit(x_all, y_all, 1)
        grid = np.linspace(x_all.min(), x_all.max(), 20)
        ax.plot(grid, slope * grid + intercept, linestyle="--", color="black", linewidth=1)
    ax.set_title(f"pooled r = {r:.2f}" if math.isfinite(r) else "pooled r: n/a", fontsize=8)
    ax.set_xlabel(DIAGNOSTIC_LABELS[name], fontsize=8)
    ax.tick_params(labelsize=7)
    return r, p


def _scatter_caption(members, drawable: list[str]) -> str:
    """Which algorithms the panels leave out, and why."""
    skipped = sorted({land.algorithm for land, _ in members if land.has_value and not land.awr})
    captions = []
    if skipped and any(name in AWR_ONLY_DIAGNOSTICS for name in drawable):
        captions.append(
            f"The ESS and Top-5 panels leave out {', '.join(skipped)}: they apply only to AWR (n/a for DDPG+BC)."
        )
    value_free = sorted({land.algorithm for land, _ in members if not land.has_value})
    if value_free:
        captions.append(
            f"Every panel leaves out {', '.join(value_free)}: it learns no value (its diagnostics are n/a)."
        )
    return " ".join(captions)


def score_geometry_figure(
    panels: Sequence[tuple[str, np.ndarray, np.ndarray]], distance_label: str, title: str, gridsize: int = 40
) -> FigureResult:
    """Hexbin density of score against distance, one panel per ``(label, distance [n], score [S, n])``.

    The seeds' scores are pooled (each seed against the shared distances); the panel title gives the pooled Pearson r
    (a distance-aligned score has r < 0). Non-finite scores (diverged seeds) are left out.
    """
    drawable, missing, stats = [], [], {}
    for label, distance, score in panels:
        x = np.tile(np.asarray(distance, dtype=float), np.atleast_2d(score).shape[0])
        y = np.asarray(score, dtype=float).reshape(-1)
        keep = np.isfinite(x) & np.isfinite(y)
        if keep.sum() < 2:
            missing.append(f"{label}: no finite scores to draw")
            continue
        drawable.append((label, x[keep], y[keep]))
    if not drawable:
        return FigureResult(None, missing)
    figure = new_figure(3.2 * len(drawable), 3.2)
    axes = figure.subplots(1, len(drawable), squeeze=False)[0]
    for ax, (label, x, y) in zip(axes, drawable, strict=True):
        image = ax.hexbin(x, y, gridsize=gridsize, bins="log", cmap="viridis", mincnt=1, linewidths=0)
        r, p = pearson(x, y)
        stats[f"r_{label}"], stats[f"p_{label}"] = r, p
        ax.set_title(f"{label} (r = {r:.2f})" if math.isfinite(r) else label, fontsize=9)
        ax.set_xlabel(distance_label)
        figure.colorbar(image, ax=ax, label="count (log)")
    axes[0].set_ylabel("state–goal score")
    figure.suptitle(title, fontsize=10)
    return FigureResult(figure, missing, stats)
