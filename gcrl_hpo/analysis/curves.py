"""A phase's learning curves: every configuration's training scalars, read from its trial's curves artifact, as one
figure (``report`` draws it per phase; the phase's study gets it as an artifact, which optuna-dashboard shows).

Each panel is one scalar (the total ``loss`` first, then the agent's own: ``value/loss``, ``actor/loss``, …; at
most :data:`MAX_PANELS`), its x axis the absolute training step. A configuration's line is the mean over its seeds;
every configuration is a thin grey line, the phase's best trial (the storage's one rule) a bold red one and the
median configuration by success a dashed blue one; a diverged member is an × at its last finite point. The y range
is that of the 1st to 99th percentile of the finite values, widened by a tenth, so one diverging configuration does
not flatten the others.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from gcrl_hpo.analysis.loading import LandscapeData, best_config
from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes
from gcrl_hpo.training.curves import CurvesError, read_curves_json

__all__ = [
    "CURVES_PREFIX",
    "MAX_PANELS",
    "ConfigCurves",
    "PhaseCurves",
    "curves_figure",
    "curves_figure_name",
    "load_phase_curves",
]

#: Scalars drawn per figure, at most (a 2 × 3 grid).
MAX_PANELS = 6


#: How the names of the learning-curves figures begin.
CURVES_PREFIX = "learning_curves_"


def curves_figure_name(landscape: str, phase: int) -> str:
    """The file name of a phase's learning-curves figure (PNG), in a report and as the phase study's artifact."""
    return f"{CURVES_PREFIX}{landscape}_phase-{phase}.png"


@dataclass
class ConfigCurves:
    """One configuration's trial in a phase: its seed-mean success and its seeds' curves and divergence steps."""

    config_index: int
    trial_number: int
    value: float
    curves: list[dict[str, Any]]
    diverged_at: list[int | None]


@dataclass
class PhaseCurves:
    """The learning curves of a phase's complete trials, its best trial, and what could not be read."""

    landscape: str
    phase: int
    configs: list[ConfigCurves] = field(default_factory=list)
    best: int | None = None
    missing: list[str] = field(default_factory=list)

    def median(self) -> ConfigCurves | None:
        """The configuration at the median rank by success (the lower of the middle two; ties by config index)."""
        if not self.configs:
            return None
        ranked = sorted(self.configs, key=lambda c: (c.value, c.config_index))
        return ranked[(len(ranked) - 1) // 2]


def load_phase_curves(landscape: LandscapeData, phase: int, store: Any) -> PhaseCurves:
    """The curves of every COMPLETE configuration of ``landscape``'s ``phase`` (from its results' curve artifact
    records), downloaded and checked (sha256); a trial stored without curves, or whose artifact cannot be read, is
    named in ``missing``."""
    rows = landscape.phase_results(phase)
    out = PhaseCurves(landscape.name, phase)
    best = best_config(landscape, phase, rows)
    out.best = None if best is None else int(best["config_index"])
    for _, row in rows.sort_values("config_index").iterrows():
        index, number, ref = int(row["config_index"]), int(row["trial_number"]), row.get("curves_artifact")
        if not isinstance(ref, dict):
            out.missing.append(f"phase {phase} config {index}: trial {number} was stored without curves")
            continue
        try:
            document = read_curves_json(download_bytes(store, ref["artifact_id"], ref["sha256"]))
        except (ArtifactError, CurvesError, OSError, ValueError) as err:
            out.missing.append(f"phase {phase} config {index}: curves of trial {number} unreadable ({err})")
            continue
        diverged = [None if d is None or d < 0 else int(d) for d in row["diverged_at"] or ()]
        out.configs.append(ConfigCurves(index, number, float(row["value"]), document["curves"], diverged))
    return out


def _series(config: ConfigCurves, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Steps and the seed-mean of scalar ``name`` (NaN where no seed has a value)."""
    steps = np.asarray(config.curves[0]["steps"], dtype=float)
    rows = [[np.nan if v is None else v for v in c["scalars"].get(name, [None] * len(steps))] for c in config.curves]
    values = np.asarray(rows, dtype=float)
    values[~np.isfinite(values)] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a step where every seed's value is missing: NaN
        return steps, np.nanmean(values, axis=0)


def _panel_names(phase: PhaseCurves) -> list[str]:
    names = sorted({name for c in phase.configs for curve in c.curves for name in curve["scalars"]})
    ordered = (["loss"] if "loss" in names else []) + [n for n in names if n != "loss"]
    return ordered[:MAX_PANELS]


def _limits(values: list[np.ndarray]) -> tuple[float, float] | None:
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
    if finite.size == 0:
        return None
    low, high = np.percentile(finite, [1, 99])
    pad = 0.1 * (high - low) or 0.1 * max(abs(high), 1e-6)
    return float(low - pad), float(high + pad)


def curves_figure(phase: PhaseCurves) -> Figure | None:
    """The phase's learning curves (see the module docstring); ``None`` when no trial has curves."""
    names = _panel_names(phase)
    if not phase.configs or not names:
        return None
    columns = min(3, len(names))
    rows = math.ceil(len(names) / columns)
    figure = Figure(figsize=(2.6 * columns, 2.2 * rows + 0.7), layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.subplots(rows, columns, squeeze=False, sharex=True)
    median = phase.median()
    for ax, name in zip(grid.reshape(-1), names, strict=False):
        drawn = []
        for config in phase.configs:
            steps, mean = _series(config, name)
            drawn.append(mean)
            if config.config_index == phase.best:
                ax.plot(steps, mean, color="tab:red", linewidth=1.8, zorder=4)
            elif median is not None and config.config_index == median.config_index:
                ax.plot(steps, mean, color="tab:blue", linewidth=1.3, linestyle="--", zorder=3)
            else:
                ax.plot(steps, mean, color="0.55", linewidth=0.6, alpha=0.6, zorder=2)
            _mark_divergence(ax, config, name)
        limits = _limits(drawn)
        if limits is not None:
            ax.set_ylim(*limits)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    for spare in grid.reshape(-1)[len(names) :]:
        spare.set_axis_off()
    for ax in grid[-1]:
        ax.set_xlabel("training step", fontsize=8)
    handles = [
        Line2D([], [], color="tab:red", linewidth=1.8, label=f"best (config {phase.best})"),
        Line2D([], [], color="tab:blue", linewidth=1.3, linestyle="--",
               label=f"median by success (config {median.config_index})" if median else "median"),
        Line2D([], [], color="0.55", linewidth=0.6, label="other configurations"),
        Line2D([], [], marker="x", color="black", linestyle="", label="diverged member (last finite point)"),
    ]  # fmt: skip
    figure.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=7, frameon=False)
    figure.suptitle(f"{phase.landscape}, phase {phase.phase}: training scalars, seed means", fontsize=10)
    return figure


def _mark_divergence(ax: Any, config: ConfigCurves, name: str) -> None:
    """An × at each diverged seed's last finite point of ``name``."""
    for seed, at in enumerate(config.diverged_at):
        if at is None or seed >= len(config.curves):
            continue
        curve = config.curves[seed]
        values = [(t, v) for t, v in zip(curve["steps"], curve["scalars"].get(name, []), strict=False) if v is not None]
        finite = [(t, v) for t, v in values if math.isfinite(v)]
        if finite:
            ax.plot(*finite[-1], marker="x", color="black", markersize=6, zorder=5)
