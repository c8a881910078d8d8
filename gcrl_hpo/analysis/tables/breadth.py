"""Table 1 (``final_landscape``): max and mean success of the final phase T, the breadth ρ_ε and the best
configuration (on every swept axis of a d-dimensional landscape)."""

from __future__ import annotations

from gcrl_hpo.analysis.loading import best_config
from gcrl_hpo.analysis.tables.core import Table, TableContext, make_table, no_target, partial_note
from gcrl_hpo.analysis.tables.formatting import (
    axes_text,
    axis_text,
    fmt,
    ident,
    ident_display,
    pinned_caption,
    sorted_targets,
)
from gcrl_hpo.metrics.breadth import landscape_breadth
from gcrl_hpo.storage.schema import PARAM_NAMES

__all__ = ["final_landscape_table"]


def final_landscape_table(ctx: TableContext) -> Table:
    """Table 1: one row per landscape with a phase to analyse."""
    rows, display, notes = [], [], []
    eps = ctx.options.epsilons
    for land, phase in sorted_targets(ctx.with_target()):
        results = land.phase_results(phase)
        breadth = landscape_breadth(results["value"].to_numpy(float), eps)
        best = best_config(land, phase, results)
        if best is None:  # no finite result (target_phase rules this out)
            continue
        row = {
            **ident(land, phase),
            "n_configs": int(len(results)),
            "design_size": land.design_size,
            "max_success": breadth.max_success,
            "mean_success": breadth.mean_success,
            **{f"rho_{e:g}": breadth.rho[float(e)] for e in eps},
            "best_config": int(best["config_index"]),
            "best_learning_rate": float(best["learning_rate"]),
            "best_awr_temperature": float(best["awr_temperature"]),
            "best_r_dist": float(best["r_dist_mean"]),
            **{f"best_{axis.name}": float(best[axis.name]) for axis in land.space_axes if axis.name not in PARAM_NAMES},
        }
        rows.append(row)
        if not land.plane:  # a d-dimensional landscape: the best configuration on every swept axis
            best_label = f"Best config ({axes_text(land.axes)})"
            best_text = f"{int(best['config_index'])} ({', '.join(axis_text(a, best[a.name]) for a in land.axes)})"
        else:
            best_label = "Best config (η, α)"
            best_text = f"{int(best['config_index'])} ({best['learning_rate']:.2e}, {best['awr_temperature']:.1f})"
        display.append(
            {
                **ident_display(land, phase),
                "Configs": f"{len(results)}/{land.design_size}",
                "Max succ.": fmt(breadth.max_success),
                "Mean succ.": fmt(breadth.mean_success),
                **{f"ρ{e:g}": fmt(breadth.rho[float(e)]) for e in eps},
                best_label: best_text,
            }
        )
        notes.extend(partial_note(land, phase, len(results)))
    pinned = pinned_caption(land for land, _ in ctx.with_target())
    return make_table("final_landscape", rows, display, missing=no_target(ctx), notes=notes, caption_extra=pinned)
