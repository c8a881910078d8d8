"""The landscape figure: one landscape's response surfaces, a row of phases (the row shows mobility).

:func:`landscape_figure` fits a Gaussian process regressor over (log₁₀ η, α) to the seed-mean R_dist of the evaluated
configurations, drawn as a filled contour, with the configurations on top, the best one by that same R_dist starred,
and the regions reaching 80 %, 90 % and 95 % of the best observed R_dist outlined (:data:`REGION_LEVELS`;
``value="value"`` draws all of it on the seed-mean success, the star then the phase's best trial). The outlines are
thresholds on the value; "top-10 %" elsewhere (table 6) is a count of configurations, so the figure never uses those
words. The surface is for the eye only: every number in the tables comes from the raw evaluations. A landscape with
more axes is drawn as the 2-D slice of two of them (``axes=``; by default the two most important by fANOVA,
:func:`default_slice_axes`): the GP is fitted over every axis and drawn with the others held at each phase's best
configuration by the measure drawn, as the title and the caption say. Pinned axes (``low == high``) are no axes of the
figure (the caption names their values); a landscape with one swept axis is drawn as a curve per phase: the GP mean ±
one standard deviation over that axis, with the configurations as dots. The GP fits are
:mod:`gcrl_hpo.analysis.gp_fits`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from gcrl_hpo.analysis.axes import Axis
from gcrl_hpo.analysis.figure_common import FigureResult, new_figure
from gcrl_hpo.analysis.gp_fits import fit_gp_curve, fit_gp_slice, fit_gp_surface
from gcrl_hpo.analysis.loading import LandscapeData, best_config
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.schema import PARAM_NAMES

__all__ = ["REGION_LEVELS", "default_slice_axes", "landscape_figure"]

#: Fractions of the best observed value outlined on the surfaces, with their colours and line widths.
REGION_LEVELS: tuple[tuple[float, str, float], ...] = (
    (0.80, "deepskyblue", 1.0),
    (0.90, "orange", 1.4),
    (0.95, "red", 1.8),
)


def _drawable_phases(
    landscape: LandscapeData, phases: Sequence[int] | None, what: str
) -> tuple[list[int], list[int], list[str]]:
    """``(phases, drawable, missing)``: the phases asked for (default: those with results), those with the 3
    configurations a ``what`` (surface, curve) needs, and what the figure lacks (incomplete phases, too few points)."""
    phases = list(phases) if phases is not None else landscape.phases_with_results()
    missing = [status.describe() for status in landscape.phases if status.phase in phases and not status.complete]
    drawable = [p for p in phases if len(landscape.phase_results(p)) >= 3]
    missing.extend(f"phase {p}: fewer than 3 configurations, no {what}" for p in phases if p not in drawable)
    return phases, drawable, missing


def _draw_regions(ax: Any, surface: Any, z: np.ndarray, levels: np.ndarray) -> tuple[Any, np.ndarray]:
    """The GP surface filled on ``levels`` and the 80/90/95 %-of-best outlines of the best observed value of ``z``;
    returns the filled contour (for the colour bar) and which configurations reach 80 % of the best."""
    clipped = np.clip(surface.z, levels[0], levels[-1])
    contour = ax.contourf(surface.x, surface.y, clipped, levels=levels, cmap="viridis")
    best_observed = float(z.max())
    for fraction, color, width in REGION_LEVELS:
        level = fraction * best_observed
        if surface.z.min() < level < surface.z.max():
            ax.contour(surface.x, surface.y, surface.z, levels=[level], colors=[color], linewidths=width)
    return contour, z >= REGION_LEVELS[0][0] * best_observed


def _measure_label(value: str) -> str:
    return "R_dist" if value == "r_dist_mean" else "success"


def _best_row(landscape: LandscapeData, phase: int, rows: Any, value: str) -> Any:
    """The configuration a panel stars: the phase's best trial when the figure draws the success (``value``), else
    the highest ``value`` (ties: the lower configuration index), so the star is best by the measure drawn."""
    if value == "value" or rows.empty:
        return best_config(landscape, phase, rows)
    order = rows.assign(_v=-rows[value].to_numpy(float))
    return order.sort_values(["_v", "config_index"], kind="stable").iloc[0].drop("_v")


def _surface_legend(figure: Figure, value: str) -> None:
    """The legend of a surface figure: every outline and every marker, all on the measure drawn."""
    label = _measure_label(value)
    handles = [Line2D([], [], color=c, linewidth=w, label=f"≥ {f:.0%} of best {label}") for f, c, w in REGION_LEVELS]
    handles += [
        Line2D([], [], marker="o", color="black", markerfacecolor="white", linestyle="", markersize=5,
               label=f"configuration ≥ {REGION_LEVELS[0][0]:.0%} of best"),
        Line2D([], [], marker="o", color="black", alpha=0.6, linestyle="", markersize=4, label="other configuration"),
        Line2D([], [], marker="*", color="red", markeredgecolor="black", linestyle="", markersize=10,
               label=f"best {label}"),
    ]  # fmt: skip
    figure.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)


def _star(ax: Any, x: float, y: float) -> None:
    """The best configuration's marker (a red star)."""
    ax.scatter([x], [y], marker="*", s=140, c="red", edgecolors="black", linewidths=0.6, zorder=5)


def _phase_title(ax: Any, landscape: LandscapeData, phase: int) -> None:
    """A panel's title: the phase, and how many configurations are done when it is incomplete."""
    status = landscape.status(phase)
    done = "" if status.complete else f" ({status.configs_done}/{status.design_size})"
    ax.set_title(f"phase {phase}{done}", fontsize=10)


def _axis_title(axis: Axis, landscape: LandscapeData) -> str:
    if axis.name == "awr_temperature":
        return "α (AWR temperature)" if landscape.awr else f"α ({landscape.extractor_label} coefficient)"
    return f"log₁₀ {axis.label}" if axis.log else axis.label


def default_slice_axes(landscape: LandscapeData, phase: int, value: str = "value", seed: int = 0) -> tuple[str, str]:
    """The two most important swept axes of ``phase`` by fANOVA main effect on ``value`` (the seed-mean success by
    default; ties go to the earlier axis), for the landscape figure's default slice. Pinned axes are never chosen;
    :class:`~gcrl_hpo.errors.GcrlHpoError` for a landscape with fewer than two swept axes (it has no slice)."""
    from gcrl_hpo.metrics.robustness import fanova_decomposition

    names = list(landscape.axis_names)
    if len(names) < 2:
        raise GcrlHpoError(
            f"{landscape.name} has {len(names)} swept axis ({', '.join(names)}): a 2-D slice needs two swept axes"
        )
    rows = landscape.phase_results(phase)
    rows = rows[np.isfinite(rows[value].to_numpy(float))]
    try:
        result = fanova_decomposition(
            rows[names].reset_index(drop=True),
            rows[value].to_numpy(float),
            seed=seed,
            log_params=[a.name for a in landscape.axes if a.log],
            pairs=False,
        )
        importance = result.main
    except (ValueError, RuntimeError):  # too few or constant results: the design's first two axes
        importance = dict.fromkeys(names, 0.0)
    order = sorted(names, key=lambda name: (-importance[name], names.index(name)))
    first, second = sorted(order[:2], key=names.index)
    return first, second


def _contour_levels(values: np.ndarray) -> np.ndarray:
    """21 contour levels spanning the finite ``values`` (shared by every phase's panel); [0, 1] if none are finite."""
    finite = values[np.isfinite(values)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1e-6
    return np.linspace(vmin, vmax, 21)


def landscape_figure(
    landscape: LandscapeData,
    phases: Sequence[int] | None = None,
    value: str = "r_dist_mean",
    grid: int = 60,
    seed: int = 0,
    axes: Sequence[str] | None = None,
) -> FigureResult:
    """One landscape's surfaces, one panel per phase (see the module docstring).

    Args:
        landscape: the landscape read by :func:`~gcrl_hpo.analysis.loading.load_landscape`.
        phases: the phases to draw (default: every phase with results).
        value: the per-configuration column fitted (``r_dist_mean``, or ``value`` for the seed-mean success).
        grid: GP grid points per axis. seed: the GP optimiser's seed.
        axes: the two axes of the drawn 2-D slice, e.g. ``("learning_rate", "expectile")``. Default: (η, α) for the
            (η, α) landscape; for one with more axes, the two most important by fANOVA
            (:func:`default_slice_axes`, on the last drawn phase). With more than two axes the GP is fitted over all
            of them and drawn with the others held at each phase's best configuration (the star), which the title and
            :attr:`~gcrl_hpo.analysis.figure_common.FigureResult.caption` say. Only swept axes can be named: an
            unknown or pinned axis raises :class:`~gcrl_hpo.errors.GcrlHpoError` naming the swept ones. A landscape
            with one swept axis is drawn as a curve per phase (``axes`` must then be left out).
    """
    if axes is not None:
        names = tuple(axes)
        if len(names) != 2 or names[0] == names[1]:
            raise GcrlHpoError(f"axes={list(names)}: name two different axes of {landscape.name}")
        for name in names:
            landscape.axis(name)  # GcrlHpoError naming the landscape's swept axes (and saying which are pinned)
    if len(landscape.axes) == 1:
        return _curve_figure(landscape, phases, value, grid, seed)
    if (axes is not None and tuple(axes) != tuple(PARAM_NAMES)) or not landscape.plane:
        return _slice_figure(landscape, phases, value, grid, seed, None if axes is None else tuple(axes))
    phases, drawable, missing = _drawable_phases(landscape, phases, "surface")
    if not drawable:
        return FigureResult(None, missing)
    results = landscape.results
    x_all = np.log10(results["learning_rate"].to_numpy(float))
    y_all = results["awr_temperature"].to_numpy(float)
    bounds = ((float(x_all.min()), float(x_all.max())), (float(y_all.min()), float(y_all.max())))
    figure = new_figure(3.2 * len(drawable) + 0.9, 3.2)
    axes = figure.subplots(1, len(drawable), squeeze=False, sharey=True)[0]
    levels = _contour_levels(results[value].to_numpy(float))
    contour = None
    for ax, phase in zip(axes, drawable, strict=True):
        rows = landscape.phase_results(phase)
        rows = rows[np.isfinite(rows[value].to_numpy(float))]
        x = np.log10(rows["learning_rate"].to_numpy(float))
        y = rows["awr_temperature"].to_numpy(float)
        z = rows[value].to_numpy(float)
        surface = fit_gp_surface(x, y, z, bounds=bounds, grid=grid, seed=seed)
        contour, inside = _draw_regions(ax, surface, z, levels)
        ax.scatter(x[~inside], y[~inside], s=10, c="black", alpha=0.6, linewidths=0)
        ax.scatter(x[inside], y[inside], s=16, facecolors="white", edgecolors="black", linewidths=0.6)
        best = _best_row(landscape, phase, rows, value)
        if best is not None:
            _star(ax, math.log10(best["learning_rate"]), best["awr_temperature"])
        _phase_title(ax, landscape, phase)
        ax.set_xlabel("log₁₀ η")
        ax.set_xlim(*bounds[0])
        ax.set_ylim(*bounds[1])
    axes[0].set_ylabel("α (AWR temperature)")
    label = _measure_label(value)
    figure.colorbar(contour, ax=list(axes), label=f"GP mean of {label} (visualisation only)", shrink=0.9, format="%.2f")
    _surface_legend(figure, value)
    figure.suptitle(f"{landscape.name}: {landscape.algorithm} on {landscape.environment}", fontsize=11)
    caption = f"Axes (η, α); {landscape.pinned_text}." if landscape.pinned_axes else ""
    return FigureResult(figure, missing, caption=caption)


def _slice_figure(
    landscape: LandscapeData,
    phases: Sequence[int] | None,
    value: str,
    grid: int,
    seed: int,
    chosen: tuple[str, str] | None,
) -> FigureResult:
    """:func:`landscape_figure` on a 2-D slice of any two axes (the others held at each phase's best configuration)."""
    phases, drawable, missing = _drawable_phases(landscape, phases, "surface")
    if not drawable:
        return FigureResult(None, missing)
    axes = landscape.axes
    names = [axis.name for axis in axes]
    defaulted = chosen is None
    if chosen is None:
        chosen = default_slice_axes(landscape, drawable[-1], seed=seed)
    i, j = names.index(chosen[0]), names.index(chosen[1])
    held = [k for k in range(len(axes)) if k not in (i, j)]
    results = landscape.results
    scaled_all = np.column_stack([axes[k].scaled(results[names[k]].to_numpy(float)) for k in range(len(axes))])
    bounds = np.column_stack([np.nanmin(scaled_all, axis=0), np.nanmax(scaled_all, axis=0)])
    figure = new_figure(3.2 * len(drawable) + 0.9, 3.5 if held else 3.2)
    panels = figure.subplots(1, len(drawable), squeeze=False, sharey=True)[0]
    levels = _contour_levels(results[value].to_numpy(float))
    contour = None
    for ax, phase in zip(panels, drawable, strict=True):
        contour = _slice_panel(ax, landscape, phase, value, (i, j), bounds, levels, grid, seed)
    panels[0].set_ylabel(_axis_title(axes[j], landscape))
    label = _measure_label(value)
    colorbar = f"GP mean of {label} (visualisation only)"
    figure.colorbar(contour, ax=list(panels), label=colorbar, shrink=0.9, format="%.2f")
    _surface_legend(figure, value)
    suptitle, caption = _slice_texts(landscape, (i, j), held, defaulted)
    figure.suptitle(suptitle, fontsize=10)
    return FigureResult(figure, missing, caption=caption)


def _slice_panel(ax, landscape: LandscapeData, phase: int, value: str, pair, bounds, levels, grid: int, seed: int):
    """One phase's panel of :func:`_slice_figure`: the GP slice through axes ``pair`` with the others held at the
    phase's best configuration (★), and every configuration projected onto it; returns the contour set."""
    axes, (i, j) = landscape.axes, pair
    names = [axis.name for axis in axes]
    held = [k for k in range(len(axes)) if k not in (i, j)]
    rows = landscape.phase_results(phase)
    rows = rows[np.isfinite(rows[value].to_numpy(float))]
    points = np.column_stack([axes[k].scaled(rows[names[k]].to_numpy(float)) for k in range(len(axes))])
    z = rows[value].to_numpy(float)
    best = _best_row(landscape, phase, rows, value)
    fixed = (
        np.array([axes[k].scaled(float(best[names[k]])) for k in range(len(axes))])
        if best is not None
        else bounds.mean(axis=1)
    )
    surface = fit_gp_slice(points, z, bounds, (i, j), fixed, grid=grid, seed=seed)
    contour, inside = _draw_regions(ax, surface, z, levels)
    x, y = points[:, i], points[:, j]
    ax.scatter(x[~inside], y[~inside], s=10, c="black", alpha=0.6, linewidths=0)
    ax.scatter(x[inside], y[inside], s=16, facecolors="white", edgecolors="black", linewidths=0.6)
    if best is not None:
        ax.scatter([fixed[i]], [fixed[j]], marker="*", s=140, c="red", edgecolors="black", linewidths=0.6, zorder=5)
    status = landscape.status(phase)
    done = "" if status.complete else f" ({status.configs_done}/{status.design_size})"
    title = f"phase {phase}{done}"
    if held and best is not None:
        title += "\n" + ", ".join(f"{axes[k].label} = {_held_text(axes[k], best[names[k]])}" for k in held)
    ax.set_title(title, fontsize=10 if not held else 8)
    ax.set_xlabel(_axis_title(axes[i], landscape))
    ax.set_xlim(*bounds[i])
    ax.set_ylim(*bounds[j])
    return contour


def _slice_texts(landscape: LandscapeData, pair, held: list[int], defaulted: bool) -> tuple[str, str]:
    """The slice figure's title and caption: which axes it cuts through and where the others are held."""
    axes, (i, j) = landscape.axes, pair
    pair_text = f"({axes[i].label}, {axes[j].label})"
    suptitle = f"{landscape.name}: {landscape.algorithm} on {landscape.environment}"
    if held:
        suptitle += f"; slice {pair_text}, other axes at the best configuration"
        why = " (the two most important by fANOVA)" if defaulted else ""
        caption = (
            f"2-D slice through {pair_text}{why} of the {len(axes)}-axis landscape: the GP is fitted over all axes and "
            f"drawn with {', '.join(axes[k].label for k in held)} held at each phase's best configuration (★; values "
            "in the panel titles); the dots are every configuration projected onto the slice."
        )
    else:
        caption = f"Axes {pair_text}."
    if landscape.pinned_axes:
        caption += f" Not axes of the landscape: {landscape.pinned_text}."
    return suptitle, caption


def _curve_figure(
    landscape: LandscapeData, phases: Sequence[int] | None, value: str, grid: int, seed: int
) -> FigureResult:
    """:func:`landscape_figure` of a landscape with one swept axis: per phase the GP mean ± one standard deviation
    over that axis (:func:`fit_gp_curve`), the configurations as dots and the best one starred."""
    phases, drawable, missing = _drawable_phases(landscape, phases, "curve")
    if not drawable:
        return FigureResult(None, missing)
    (axis,) = landscape.axes
    results = landscape.results
    scaled_all = axis.scaled(results[axis.name].to_numpy(float))
    bounds = (float(np.nanmin(scaled_all)), float(np.nanmax(scaled_all)))
    figure = new_figure(3.2 * len(drawable) + 0.4, 3.2)
    panels = figure.subplots(1, len(drawable), squeeze=False, sharey=True)[0]
    for ax, phase in zip(panels, drawable, strict=True):
        rows = landscape.phase_results(phase)
        rows = rows[np.isfinite(rows[value].to_numpy(float))]
        x = axis.scaled(rows[axis.name].to_numpy(float))
        z = rows[value].to_numpy(float)
        curve = fit_gp_curve(x, z, bounds, grid=grid, seed=seed)
        ax.fill_between(curve.x, curve.mean - curve.std, curve.mean + curve.std, color="tab:blue", alpha=0.25)
        ax.plot(curve.x, curve.mean, color="tab:blue", linewidth=1.5)
        ax.scatter(x, z, s=14, c="black", alpha=0.7, linewidths=0, zorder=4)
        best = _best_row(landscape, phase, rows, value)
        if best is not None:
            _star(ax, axis.scaled(float(best[axis.name])), float(best[value]))
        _phase_title(ax, landscape, phase)
        ax.set_xlabel(_axis_title(axis, landscape))
        ax.set_xlim(*bounds)
    label = _measure_label(value)
    panels[0].set_ylabel(label)
    handles = [
        Line2D([], [], color="tab:blue", linewidth=1.5, label="GP mean ± 1 std (visualisation only)"),
        Line2D([], [], marker="o", color="black", linestyle="", markersize=4, label="configurations"),
        Line2D([], [], marker="*", color="red", linestyle="", markersize=10, label=f"best {label}"),
    ]
    figure.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
    figure.suptitle(f"{landscape.name}: {landscape.algorithm} on {landscape.environment}; {axis.label}", fontsize=10)
    caption = (
        f"One swept axis, {axis.label}: per phase the GP mean ± one standard deviation of {label} over "
        f"{_axis_title(axis, landscape)}, the dots every configuration, ★ the best."
    )
    if landscape.pinned_axes:
        caption += f" Not axes of the landscape: {landscape.pinned_text}."
    return FigureResult(figure, missing, caption=caption)


def _held_text(axis: Axis, value: Any) -> str:
    number = float(value)
    if axis.integer:
        return str(int(round(number)))
    return f"{number:.2e}" if axis.log else f"{number:.3g}"
