"""The paper's tables, built from the storage alone (one landscape, or a suite of several analysed together).

:func:`analyze` reads each landscape with :func:`~gcrl_hpo.analysis.loading.load_landscape` (the storage reader),
computes the metrics with the pure functions of :mod:`gcrl_hpo.analysis` and returns an :class:`Analysis`: one
:class:`Table` per table of the paper, each with a numeric ``frame`` (CSV/JSON), a formatted ``display`` in the
paper's layout (Markdown/LaTeX/console), an optional per-environment ``summary``, and the lists ``missing`` (what the
table needs and the storage does not hold yet) and ``notes`` (choices made, e.g. which phase stood in for an
unfinished final phase).

A suite row is one landscape, i.e. one agent × environment (dataset); rows are sorted by environment, then algorithm.

Which phase is "the final phase T": ``phase`` if given (analysed as far as it goes, even if unfinished); otherwise
the landscape's last phase P if it is complete, else its last complete phase, else its last phase with any result —
each substitution is named in the notes. Phase-resolved tables (3, 6, 11) use every phase with results; mobility uses
only complete phases (a top-10 % set of a partial phase is not the phase's top set).

Tables (``TABLE_KEYS``, numbered as in the issue):

1. ``final_landscape`` — max and mean success, ρ_0.9, ρ_0.8 (and the best configuration).
2. ``compact_diagnostics`` — FR-AUC, Gap, MRR, ESS, Top-5, Sat and max success at the best-success configuration.
3. ``phase_ess`` — per phase ESS mean ± std over configurations × seeds, Pearson r with R̃_t and its p.
4. ``advantage_rank`` — seed Spearman r and oracle Spearman r (raw arrays of the best configuration).
5. ``seed_variance`` — ν = mean unbiased seed variance; per environment min / max / mean over algorithms.
6. ``phase_mobility`` — Jaccard of adjacent top-10 % sets and centroid drift; per environment means.
7. ``subsampling`` — agreement of close algorithm pairs on q ∈ {32, 48} subsamples (1000, seed 42).
8. ``wmax`` — ESS and Top-5 for w_max ∈ {20, 50, 100, 200} (raw arrays of every configuration).
9. ``normalization`` — ESS under raw, z-score, clipped-std and rank advantages (raw arrays).
10. ``sampled_space`` — R² of the log-linear fits with bootstrap margins, random-forest PD ranges.
11. ``fanova`` — fANOVA importances per phase, interaction mass, cosine distance to the previous phase.

A landscape with more axes than (η, α) (its spec's ``search_space``; see
:attr:`~gcrl_hpo.analysis.loading.LandscapeData.axes`) is analysed over every axis where the paper's formulas
generalise: table 1 names the best configuration on every axis, table 6's centroids are in min–max scaled coordinates
of every axis (log where the axis is log), table 10 has an R² and a PD range per axis (R²_main over all axes, R²_full
with every pairwise product), table 11 the fANOVA main effect of every axis and every pairwise interaction; ρ_ε, the
maxima and means, seed variance and subsampling are over configurations and unchanged. An (η, α) landscape reads and
prints exactly as before.

A pinned axis (``low == high`` in the spec: every configuration has that value) is not an axis of the analysis
(:attr:`~gcrl_hpo.analysis.loading.LandscapeData.axes` holds the swept ones): a landscape whose swept axes are not
exactly (η, α) — more axes, or η or α pinned, down to a single swept axis — takes the d-dimensional forms over its swept
axes, and tables 1, 6, 10 and 11 name its pinned values once in their caption (``α pinned at 10``).

A DDPG+BC landscape (``extractor = "ddpgbc"`` in its agent config) has no AWR weights: its ESS, Top-5 and Sat
(tables 2, 3, 8, 9) print :data:`NOT_APPLICABLE` and the table's caption says once that they apply only to AWR
(:data:`AWR_ONLY_FOOTNOTE`); FR-AUC, Gap and MRR print as usual.

Per-seed scalar diagnostics come from the trial attribute ``diagnostics`` (:data:`TrialAttr.DIAGNOSTICS`, keys
:data:`~gcrl_hpo.metrics.extraction.DIAGNOSTIC_NAMES`); the raw arrays (tables 4, 8, 9) from a per-trial artifact
found by :class:`~gcrl_hpo.analysis.loading.StoredRawArrays` and decoded by :mod:`gcrl_hpo.storage.raw_arrays`
(or any :data:`~gcrl_hpo.analysis.loading.RawArraySource`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from optuna.storages import BaseStorage

from gcrl_hpo.analysis.loading import (
    Axis,
    LandscapeData,
    RawArraySource,
    StoredRawArrays,
    best_config,
    diagnostic_matrix,
    load_landscape,
    per_seed_matrix,
)
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.breadth import landscape_breadth, seed_variance
from gcrl_hpo.metrics.extraction import (
    AWR_ONLY_DIAGNOSTICS,
    DIAGNOSTIC_NAMES,
    NORMALIZATIONS,
    PAPER_W_MAX,
    PAPER_W_MAX_GRID,
    TRAIN_ESS,
    TRAIN_ESS_256,
    normalization_sensitivity,
    oracle_rank_alignment,
    seed_rank_stability,
    wmax_sensitivity,
)
from gcrl_hpo.metrics.robustness import (
    PAPER_SUBSAMPLE_SIZES,
    axis_partial_dependence,
    axis_r2,
    axis_unit_coordinates,
    centroid_drift,
    cosine_distance,
    fanova_decomposition,
    fanova_importances,
    jaccard,
    log_linear_r2,
    partial_dependence_ranges,
    phase_resolved_correlation,
    subsampling_stability,
    top_set,
)
from gcrl_hpo.storage.raw_arrays import RawArrays
from gcrl_hpo.storage.schema import PARAM_NAMES, TrialAttr

__all__ = [
    "AWR_ONLY_FOOTNOTE",
    "DIAGNOSTIC_LABELS",
    "NOT_APPLICABLE",
    "TABLE_KEYS",
    "TABLE_TITLES",
    "Analysis",
    "AnalysisOptions",
    "Table",
    "analyze",
    "build_table",
    "resolve_table_keys",
]

#: How the diagnostics are labelled in the tables and figures.
DIAGNOSTIC_LABELS: dict[str, str] = {
    "fr_auc": "FR-AUC",
    "gap": "Gap",
    "mrr": "MRR",
    "ess": "ESS",
    TRAIN_ESS: "ESS (training)",
    "top5": "Top-5",
    "saturation": "Sat",
}
#: What a table shows for a diagnostic that does not apply to the landscape (ESS, Top-5, Sat of a DDPG+BC landscape).
NOT_APPLICABLE = "n/a"
#: The footnote of every table that shows :data:`NOT_APPLICABLE` (appended once to its caption).
AWR_ONLY_FOOTNOTE = (
    "n/a: ESS, Top-5 and Sat (and every number derived from the AWR weights w = min{exp(α A), w_max}) apply only to "
    "AWR policy extraction; a DDPG+BC landscape weighs no samples, so they are not applicable there (FR-AUC, Gap and "
    "MRR apply to both)."
)
#: The tables, in the issue's order (table number = position + 1).
TABLE_KEYS: tuple[str, ...] = (
    "final_landscape",
    "compact_diagnostics",
    "phase_ess",
    "advantage_rank",
    "seed_variance",
    "phase_mobility",
    "subsampling",
    "wmax",
    "normalization",
    "sampled_space",
    "fanova",
)
TABLE_TITLES: dict[str, str] = {
    "final_landscape": "Final-phase success and landscape breadth",
    "compact_diagnostics": "Compact diagnostic suite at the best-success checkpoint",
    "phase_ess": "Phase-resolved AWR concentration (ESS) and its correlation with return",
    "advantage_rank": "Advantage-rank stability and oracle alignment",
    "seed_variance": "Final-phase seed variance",
    "phase_mobility": "Phase mobility of the top-10 % configurations",
    "subsampling": "Subsampling stability for close method pairs",
    "wmax": "Sensitivity of AWR concentration to the clipping ceiling w_max",
    "normalization": "Advantage-normalisation sensitivity (diagnostic only)",
    "sampled_space": "Sensitivity within the sampled search space",
    "fanova": "fANOVA importances per phase",
}
_CAPTIONS: dict[str, str] = {
    "final_landscape": "ρ_0.9 and ρ_0.8 are relative to each method's best sampled configuration; mean and maximum "
    "success (over configurations of the seed-mean success) give the absolute scale.",
    "compact_diagnostics": "Seed means of the stored per-seed diagnostics of the best configuration of the phase "
    "(highest mean success), each the mean over the probe's validation batches. Random MRR over 256 candidates ≈ "
    "0.024.",
    "phase_ess": "Mean ± std of ESS_t(λ, k) over configurations × seeds, the ESS of the AWR weights on B = 256 "
    "samples of the actor minibatch of the phase's last training step (as the paper logs them: a fixed subset of the "
    "first 256 of the 1,024-sample minibatch; all of it when smaller); Pearson r with R̃_t(λ, k) = "
    "R_t(λ, k)/max_λ' R_t(λ', k) (R = R_dist) and its two-sided p.",
    "advantage_rank": "Seed r: mean pairwise Spearman r of the seeds' matched-goal advantages on shared transitions. "
    "Oracle r: Spearman r with the stored oracle (Euclidean progress) advantage. Best configuration of the phase.",
    "seed_variance": "ν = mean over configurations of the unbiased seed variance σ²(λ) of the single-seed success; "
    "the summary gives min, max and mean of ν over the algorithms of each environment.",
    "phase_mobility": "J_t: Jaccard overlap of the top-10 % sets (q = ⌈0.1·|C|⌉) of phases t and t+1; d_t: distance "
    "of their centroids in min–max scaled (log η, α). Means over the transitions; the summary averages algorithms.",
    "subsampling": "Agreement (%) of the full-grid ordering μ(a₁) > μ(a₂) on 1000 configuration subsamples of size q "
    "(without replacement, common indices, np.random.default_rng(42)); only pairs below 100 % at some q.",
    "wmax": "ESS and Top-5 of w = min{exp(α A⁺), w_max} over the concatenated matched-goal advantages A⁺(λ) of each "
    "configuration, averaged over configurations.",
    "normalization": "ESS of min{exp(α_eff φ(A⁺)), 100}, α_eff = α(λ) for raw and 1 otherwise, averaged over "
    "configurations. Rank normalisation collapses ESS to ≈ 0.924 by construction.",
    "sampled_space": "R² of OLS fits of S̄_T on z(log η), z(log α), both, and with their product, ± half-width of "
    "the 2000-bootstrap 95 % interval; partial-dependence ranges of a 500-tree random forest on (log η, log α).",
    "fanova": "Unnormalised fANOVA main-effect importances of log η and α for the seed-mean success (interaction = "
    "1 − their sum), and the cosine distance of the whole importance vector (η, α, interaction) to the previous "
    "phase's. fANOVA by Optuna's FanovaImportanceEvaluator (64 trees, the variance decomposition uniform over "
    "log₁₀ η and α); the paper ran fANOVA through DeepCAVE, which cannot be installed beside Python 3.11.",
}


# ---------------------------------------------------------------------------------------------------------------------
# Options


@dataclass(frozen=True)
class AnalysisOptions:
    """Knobs of the analysis; the defaults are the paper's.

    Attributes:
        phase: analyse this phase as "the final phase T" (``None``: see the module docstring).
        epsilons: the ε of ρ_ε. top_fraction: the top-set fraction of mobility (10 %).
        subsample_sizes, subsample_boot, subsample_seed: subsampling stability (q ∈ {32, 48}, 1000, 42).
        r2_boot: bootstrap resamples of the R² margins (2000). n_trees: random-forest trees (500).
        pd_grid: partial-dependence grid points (40). seed: seed of the bootstrap, forest and fANOVA.
        w_max_grid: the clipping ceilings of table 8. n_jobs: random-forest parallelism.
        diagnostics: which extraction diagnostics are read: ``"auto"`` (those recomputed by ``gcrl-hpo diagnose``
            where a configuration has them, else the trial-time ones), ``"trial"`` (trial-time only) or
            ``"recomputed"`` (recomputed only).
    """

    phase: int | None = None
    epsilons: tuple[float, ...] = (0.9, 0.8)
    top_fraction: float = 0.10
    subsample_sizes: tuple[int, ...] = PAPER_SUBSAMPLE_SIZES
    subsample_boot: int = 1000
    subsample_seed: int = 42
    r2_boot: int = 2000
    n_trees: int = 500
    pd_grid: int = 40
    seed: int = 0
    w_max_grid: tuple[float, ...] = PAPER_W_MAX_GRID
    n_jobs: int = 1
    diagnostics: str = "auto"


# ---------------------------------------------------------------------------------------------------------------------
# Tables


@dataclass
class Table:
    """One table: numeric ``frame`` (CSV/JSON), formatted ``display`` (paper layout), optional per-environment
    ``summary`` (numeric) and ``summary_display``, what is ``missing`` or worth a ``note``, and ``inputs``: which
    inputs its numbers come from where the storage holds a choice (the negatives of table 2, the ESS batch of table 3),
    one line per landscape."""

    key: str
    number: int
    title: str
    caption: str
    frame: pd.DataFrame
    display: pd.DataFrame
    summary: pd.DataFrame | None = None
    summary_display: pd.DataFrame | None = None
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        return self.frame.empty

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: ``{key, number, title, caption, columns, rows, summary, missing, notes, inputs}`` (NaN → null)."""
        return {
            "key": self.key,
            "number": self.number,
            "title": self.title,
            "caption": self.caption,
            "columns": [str(c) for c in self.frame.columns],
            "rows": _records(self.frame),
            "summary": None if self.summary is None else _records(self.summary),
            "missing": list(self.missing),
            "notes": list(self.notes),
            "inputs": list(self.inputs),
        }


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return json.loads(frame.to_json(orient="records", double_precision=15)) if not frame.empty else []


@dataclass
class Analysis:
    """The result of :func:`analyze`: the landscapes read, the phase analysed as T for each, and the tables."""

    landscapes: list[LandscapeData]
    targets: dict[str, int | None]
    tables: dict[str, Table]
    options: AnalysisOptions
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def missing(self) -> list[str]:
        """Every missing item: the landscapes' unfinished phases and each table's missing inputs."""
        out = [f"{land.name}: {line}" for land in self.landscapes for line in land.missing()]
        for table in self.tables.values():
            out.extend(f"table {table.number} ({table.key}): {line}" for line in table.missing)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary: landscapes (status per phase), the T per landscape, every table."""
        return {
            "landscapes": [
                {
                    "name": land.name,
                    "agent": land.agent,
                    "dataset": land.dataset,
                    "num_phases": land.num_phases,
                    "design_size": land.design_size,
                    "complete": land.complete,
                    "target_phase": self.targets.get(land.name),
                    "phases": [
                        {
                            "phase": p.phase,
                            "exists": p.exists,
                            "status": p.status,
                            "configs_done": p.configs_done,
                            "design_size": p.design_size,
                            "complete": p.complete,
                        }
                        for p in land.phases
                    ],
                    "missing": land.missing(),
                    "warnings": land.warnings,
                }
                for land in self.landscapes
            ],
            "phase": self.options.phase,
            "main_table": TABLE_KEYS[0],
            "tables": {key: table.to_dict() for key, table in self.tables.items()},
            "notes": list(self.notes),
            "missing": self.missing,
        }


@dataclass
class _Context:
    landscapes: list[LandscapeData]
    targets: dict[str, int | None]
    options: AnalysisOptions
    raw: RawArraySource | None
    raw_cache: dict[tuple[str, int, int], RawArrays | None] = field(default_factory=dict)

    def raw_arrays(self, landscape: LandscapeData, phase: int, row: pd.Series) -> RawArrays | None:
        key = (landscape.name, phase, int(row["config_index"]))
        if key not in self.raw_cache:
            self.raw_cache[key] = None if self.raw is None else self.raw(landscape, phase, row)
        return self.raw_cache[key]

    def with_target(self) -> list[tuple[LandscapeData, int]]:
        return [(land, t) for land in self.landscapes if (t := self.targets.get(land.name)) is not None]


# -- formatting -------------------------------------------------------------------------------------------------------


def _f(value: Any, digits: int = 2) -> str:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "–" if not math.isfinite(number) else f"{number:.{digits}f}"


def _pm(mean: float, spread: float, digits: int = 2) -> str:
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.{digits}f} ± {spread:.{digits}f}" if math.isfinite(spread) else f"{mean:.{digits}f}"


def _p(value: float) -> str:
    if not math.isfinite(value):
        return "–"
    return "<0.01" if value < 0.01 else f"{value:.2f}"


def _sorted(landscapes: Iterable[tuple[LandscapeData, int]]) -> list[tuple[LandscapeData, int]]:
    return sorted(landscapes, key=lambda item: (item[0].environment, item[0].algorithm, item[0].name))


def _ident(land: LandscapeData, phase: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"environment": land.environment, "algorithm": land.algorithm, "landscape": land.name}
    if phase is not None:
        out["phase"] = int(phase)
    return out


def _ident_display(land: LandscapeData, phase: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"Environment": land.environment, "Algorithm": land.algorithm, "Landscape": land.name}
    if phase is not None:
        out["Phase"] = str(phase)
    return out


def _table(key: str, rows: list[dict], display: list[dict], **extra: Any) -> Table:
    columns = extra.pop("columns", None)
    caption = _CAPTIONS[key] + (f" {extra.pop('caption_extra')}" if extra.get("caption_extra") else "")
    extra.pop("caption_extra", None)
    frame = pd.DataFrame(rows, columns=columns)
    return Table(
        key=key,
        number=TABLE_KEYS.index(key) + 1,
        title=TABLE_TITLES[key],
        caption=caption,
        frame=frame,
        display=pd.DataFrame(display).fillna("–"),
        **extra,
    )


def _no_target(ctx: _Context) -> list[str]:
    return [
        f"{land.name}: no phase with results to analyse" for land in ctx.landscapes if ctx.targets[land.name] is None
    ]


def _awr_only(name: str, land: LandscapeData) -> bool:
    """Whether diagnostic ``name`` does not apply to ``land`` (an AWR-weight diagnostic of a non-AWR landscape)."""
    return name in AWR_ONLY_DIAGNOSTICS and not land.awr


def _footnote(lands: Iterable[LandscapeData]) -> str:
    """:data:`AWR_ONLY_FOOTNOTE` when one of ``lands`` is not extracted by AWR (its AWR diagnostics show n/a)."""
    return AWR_ONLY_FOOTNOTE if any(not land.awr for land in lands) else ""


def _join(*parts: str) -> str:
    return " ".join(part for part in parts if part)


def _axis_text(axis: Axis, value: Any) -> str:
    """One axis value as the tables print it: η as 1.23e-04, α with one decimal, an integer axis as an integer, a
    log axis in e-notation, any other with three significant digits."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(number):
        return "–"
    if axis.name == "learning_rate":
        return f"{number:.2e}"
    if axis.name == "awr_temperature":
        return f"{number:.1f}"
    if axis.integer:
        return str(int(round(number)))
    return f"{number:.2e}" if axis.log else f"{number:.3g}"


def _axes_text(axes: Sequence[Axis], scaled: bool = False) -> str:
    """``η, α, batch_size, expectile`` (``scaled``: ``log₁₀ η, α, log₁₀ batch_size, expectile``)."""
    return ", ".join(f"log₁₀ {a.label}" if scaled and a.log else a.label for a in axes)


def _d_dimensional(lands: Iterable[LandscapeData]) -> list[LandscapeData]:
    """The landscapes whose swept axes are not exactly the paper's (η, α) (more axes, or η or α pinned)."""
    return [land for land in lands if not land.plane]


def _pinned_caption(lands: Iterable[LandscapeData]) -> str:
    """``Pinned axes (…): L: α pinned at 10.`` for the landscapes with pinned axes (``""`` when none has one)."""
    pinned = [land for land in lands if land.pinned_axes]
    if not pinned:
        return ""
    return (
        "Pinned axes (one value in every configuration, so not analysed): "
        + "; ".join(f"{land.name}: {land.pinned_text}" for land in pinned)
        + "."
    )


def _r2_key(name: str) -> str:
    """The frame's name of an axis in table 10 (``eta`` and ``alpha`` as the (η, α) table has them)."""
    return {"learning_rate": "eta", "awr_temperature": "alpha"}.get(name, name)


def _partial_note(land: LandscapeData, phase: int, n: int) -> list[str]:
    status = land.status(phase)
    if n < status.design_size:
        return [f"{land.name}: phase {phase} analysed on {n}/{status.design_size} configurations"]
    return []


# -- 1 -----------------------------------------------------------------------------------------------------------------


def _final_landscape(ctx: _Context) -> Table:
    rows, display, notes = [], [], []
    eps = ctx.options.epsilons
    for land, phase in _sorted(ctx.with_target()):
        results = land.phase_results(phase)
        breadth = landscape_breadth(results["value"].to_numpy(float), eps)
        best = best_config(land, phase, results)
        if best is None:  # no finite result (target_phase rules this out)
            continue
        row = {
            **_ident(land, phase),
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
            best_label = f"Best config ({_axes_text(land.axes)})"
            best_text = f"{int(best['config_index'])} ({', '.join(_axis_text(a, best[a.name]) for a in land.axes)})"
        else:
            best_label = "Best config (η, α)"
            best_text = f"{int(best['config_index'])} ({best['learning_rate']:.2e}, {best['awr_temperature']:.1f})"
        display.append(
            {
                **_ident_display(land, phase),
                "Configs": f"{len(results)}/{land.design_size}",
                "Max succ.": _f(breadth.max_success),
                "Mean succ.": _f(breadth.mean_success),
                **{f"ρ{e:g}": _f(breadth.rho[float(e)]) for e in eps},
                best_label: best_text,
            }
        )
        notes.extend(_partial_note(land, phase, len(results)))
    pinned = _pinned_caption(land for land, _ in ctx.with_target())
    return _table("final_landscape", rows, display, missing=_no_target(ctx), notes=notes, caption_extra=pinned)


# -- 2 -----------------------------------------------------------------------------------------------------------------


def _compact_diagnostics(ctx: _Context) -> Table:
    rows, display, missing, inputs = [], [], _no_target(ctx), []
    described: list[str] = []
    for land, phase in _sorted(ctx.with_target()):
        results = land.phase_results(phase)
        best = best_config(land, phase, results)
        if best is None:  # no finite result (target_phase rules this out)
            continue
        diag = best["diagnostics"] or {}
        values = {}
        absent = []
        for name in DIAGNOSTIC_NAMES:
            if _awr_only(name, land):  # stored as NaN: not missing, not applicable
                values[name] = math.nan
                continue
            series = diag.get(name)
            finite = [v for v in (series or ()) if math.isfinite(v)]
            values[name] = float(np.mean(finite)) if finite else math.nan
            if not finite:
                absent.append(name)
        if absent:
            missing.append(
                f"{land.name}: diagnostics {', '.join(absent)} of trial {int(best['trial_number'])} (config "
                f"{int(best['config_index'])}, phase {phase}) are not stored (trial attribute "
                f"{TrialAttr.DIAGNOSTICS!r})"
            )
        probe = best["probe"]
        where = "recomputed by gcrl-hpo diagnose" if probe.source == "recomputed" else "the landscape's probe"
        line = f"{land.name}: {probe.describe()}, {where}"
        if probe.negatives == "random" and probe.source == "spec":
            line += (
                " (as stored with the landscape; landscapes created before the paper's cross-goal negatives became "
                f"the default read as random: `gcrl-hpo diagnose {land.name}` recomputes them with cross-goal ones)"
            )
        inputs.append(line)
        described.append(probe.describe())
        rows.append(
            {
                **_ident(land, phase),
                "best_config": int(best["config_index"]),
                **values,
                "max_success": float(best["value"]),
                "negatives": probe.negatives,
                "num_negatives": probe.num_negatives,
                "probe_source": probe.source,
            }
        )
        display.append(
            {
                **_ident_display(land, phase),
                **{
                    DIAGNOSTIC_LABELS[n]: NOT_APPLICABLE if _awr_only(n, land) else _f(values[n], 3)
                    for n in DIAGNOSTIC_NAMES
                },
                "Max success": _f(best["value"]),
                "Negatives": f"{probe.negatives} (K = {probe.num_negatives})",
            }
        )
    if len(set(described)) == 1:
        for shown in display:
            del shown["Negatives"]
        extra = f"FR-AUC, Gap and MRR rank each matched goal against {described[0]}."
    elif described:
        extra = "FR-AUC, Gap and MRR rank each matched goal against the negatives named in the column Negatives."
    else:
        extra = ""
    extra = _join(extra, _footnote(land for land, _ in ctx.with_target()))
    return _table("compact_diagnostics", rows, display, missing=missing, inputs=inputs, caption_extra=extra)


# -- 3 -----------------------------------------------------------------------------------------------------------------


#: Table 3's sources of ESS_t(λ, k), in order of preference: (diagnostic, frame label, display marker).
_PHASE_ESS_SOURCES: tuple[tuple[str, str, str], ...] = (
    (TRAIN_ESS_256, "training-256", ""),
    (TRAIN_ESS, "training-full", " ‡"),
    ("ess", "probe", " †"),
)


def _per_configuration_batch(land: LandscapeData, source: str) -> bool:
    """Whether table 3's ESS of ``source`` was computed on each configuration's own B: a training-time ESS of a
    landscape that sweeps ``batch_size``."""
    return source.startswith("training") and "batch_size" in land.axis_names


def _ess_batch(land: LandscapeData, source: str) -> int | None:
    """The B that table 3's ESS of ``source`` was computed on (``None`` where it is each configuration's own, or
    where the stored agent config names none)."""
    if _per_configuration_batch(land, source):
        return None
    if source == "training-256":
        return min(256, land.train_batch_size) if land.train_batch_size else 256
    if source == "training-full":
        return land.train_batch_size
    return land.probe.batch_size


def _phase_ess(ctx: _Context) -> Table:
    rows, missing, partial, inputs = [], [], [], []
    wide: dict[str, dict[str, Any]] = {}
    for land in sorted(ctx.landscapes, key=lambda x: (x.environment, x.algorithm, x.name)):
        entry = wide.setdefault(land.name, {"Environment": land.environment, "Algorithm": land.algorithm})
        entry["Landscape"] = land.name
        used: dict[str, list[int]] = {}
        for phase in land.phases_with_results():
            results = land.phase_results(phase)
            if not land.awr:  # ESS of AWR weights: not applicable to a DDPG+BC landscape
                nan = math.nan
                rows.append(
                    {
                        **_ident(land, phase),
                        **{"ess_mean": nan, "ess_std": nan, "r": nan, "p": nan, "n": 0},
                        **{"source": NOT_APPLICABLE, "batch": None},
                    }
                )
                for column in ("ESS", "r", "p"):
                    entry[f"P{phase} {column}"] = NOT_APPLICABLE
                continue
            # The paper's table reads the training-time advantages (the actor minibatch of the phase's last step) on
            # B = 256; landscapes stored before the 256-sample subset fall back to the full minibatch, and those
            # before training-time advantages to the validation probe's ESS.
            chosen = next((c for c in _PHASE_ESS_SOURCES if diagnostic_matrix(results, c[0])[1].any()), None)
            if chosen is None:
                missing.append(f"{land.name} phase {phase}: no configuration has the per-seed diagnostic 'ess'")
                continue
            name, source, marker = chosen
            ess, has = diagnostic_matrix(results, name)
            used.setdefault(source, []).append(phase)
            unevaluated = int(np.sum(~np.isfinite(ess[has])))
            if unevaluated:
                partial.append(
                    f"{land.name} phase {phase}: {unevaluated} (configuration, seed) cells without ESS "
                    "(not evaluated) left out"
                )
            if not has.all():
                missing.append(
                    f"{land.name} phase {phase}: '{name}' missing for {int((~has).sum())}/{len(has)} configurations "
                    "(left out)"
                )
            r_dist = per_seed_matrix(results["r_dist"], f"{land.name} phase {phase} r_dist")
            corr = phase_resolved_correlation(ess[has], r_dist[has])
            rows.append(
                {
                    **_ident(land, phase),
                    "ess_mean": corr.mean,
                    "ess_std": corr.std,
                    "r": corr.r,
                    "p": corr.p,
                    "n": corr.n,
                    "source": source,
                    "batch": _ess_batch(land, source),
                }
            )
            partial.extend(_partial_note(land, phase, len(results)))
            entry[f"P{phase} ESS"] = _pm(corr.mean, corr.std) + marker
            entry[f"P{phase} r"] = _f(corr.r)
            entry[f"P{phase} p"] = _p(corr.p)
        for source, phases in used.items():
            batch = _ess_batch(land, source)
            at = f"phase{'s' if len(phases) > 1 else ''} {', '.join(map(str, phases))}"
            if _per_configuration_batch(land, source):
                inputs.append(
                    f"{land.name} ({at}): ESS on each configuration's own last training minibatch (its batch_size "
                    "axis value B"
                    + (", capped at its first 256 samples)" if source == "training-256" else ", read as stored ‡)")
                )
            elif source == "training-256" and land.train_batch_size and land.train_batch_size <= 256:
                inputs.append(
                    f"{land.name} ({at}): ESS on B = {batch}, the whole last training minibatch (the paper's B = 256 "
                    "is a fixed subset of the first 256 samples of a larger one)"
                )
            elif source == "training-256":
                inputs.append(
                    f"{land.name} ({at}): ESS on B = {batch}, a fixed subset of the first 256 samples of the last "
                    f"training minibatch (of {land.train_batch_size or '?'})"
                )
            elif source == "training-full":
                inputs.append(
                    f"{land.name} ({at}): ESS on the full last training minibatch, B = {batch or '?'} ‡ (stored before "
                    "the 256-sample ESS was recorded; read as stored)"
                )
            else:
                inputs.append(
                    f"{land.name} ({at}): ESS of the validation probe's matched-goal advantages, B = {batch} per "
                    "batch † (no training-time ESS stored)"
                )
    display = [entry for entry in wide.values() if len(entry) > 3]
    columns = [
        "environment",
        "algorithm",
        "landscape",
        "phase",
        "ess_mean",
        "ess_std",
        "r",
        "p",
        "n",
        "source",
        "batch",
    ]
    computed = any(row["source"] != NOT_APPLICABLE for row in rows)
    notes = (["std over (configuration, seed) pairs with ddof = 0"] if computed else []) + partial
    if any(row["source"] == "training-full" for row in rows):
        notes.append("‡ ESS on the full training minibatch (no 256-sample ESS stored)")
    if any(row["source"] == "probe" for row in rows):
        notes.append("† ESS of the validation probe's matched-goal advantages (no training-time ESS stored)")
    return _table(
        "phase_ess",
        rows,
        display,
        missing=missing,
        notes=notes,
        columns=columns,
        inputs=inputs,
        caption_extra=_footnote(ctx.landscapes),
    )


# -- 4 -----------------------------------------------------------------------------------------------------------------


def _advantage_rank(ctx: _Context) -> Table:
    rows, display, missing = [], [], _no_target(ctx)
    for land, phase in _sorted(ctx.with_target()):
        best = best_config(land, phase)
        if best is None:  # no finite result (target_phase rules this out)
            continue
        raw = ctx.raw_arrays(land, phase, best)
        if raw is None:
            missing.append(
                f"{land.name}: raw arrays (matched-goal advantages per seed) of config {int(best['config_index'])} "
                f"phase {phase} are not available"
            )
            continue
        seed_r = seed_rank_stability(raw.adv_matched) if raw.adv_matched.shape[0] >= 2 else math.nan
        if raw.adv_matched.shape[0] < 2:
            missing.append(f"{land.name}: seed r needs ≥ 2 seeds in the raw arrays")
        oracle_r = math.nan
        if raw.oracle_adv is None:
            missing.append(f"{land.name}: the raw arrays hold no oracle advantage (oracle r)")
        else:
            oracle_r = oracle_rank_alignment(raw.adv_matched, raw.oracle_adv)
        rows.append(
            {
                **_ident(land, phase),
                "config": int(best["config_index"]),
                "seed_spearman": seed_r,
                "oracle_spearman": oracle_r,
                "n_transitions": int(raw.adv_matched.shape[1]),
            }
        )
        display.append({**_ident_display(land, phase), "Seed r": _f(seed_r, 3), "Oracle r": _f(oracle_r, 3)})
    return _table("advantage_rank", rows, display, missing=missing)


# -- 5 -----------------------------------------------------------------------------------------------------------------


def _seed_variance(ctx: _Context) -> Table:
    rows, display, missing, notes = [], [], _no_target(ctx), []
    for land, phase in _sorted(ctx.with_target()):
        results = land.phase_results(phase)
        success = per_seed_matrix(results["success"], f"{land.name} phase {phase} success")
        if success.shape[1] < 2:
            missing.append(f"{land.name}: seed variance needs ≥ 2 seeds (has {success.shape[1]})")
            continue
        var = seed_variance(success)
        rows.append(
            {
                **_ident(land, phase),
                "n_configs": int(len(results)),
                "n_seeds": int(success.shape[1]),
                "mean_seed_variance": float(var.mean()),
                "max_seed_variance": float(var.max()),
            }
        )
        display.append(
            {
                **_ident_display(land, phase),
                "Mean seed var. ν": _f(var.mean(), 4),
                "Max σ²(λ)": _f(var.max(), 4),
            }
        )
        notes.extend(_partial_note(land, phase, len(results)))
    frame_rows = pd.DataFrame(rows)
    summary = summary_display = None
    if rows:
        grouped = frame_rows.groupby("environment")["mean_seed_variance"]
        summary = pd.DataFrame(
            {
                "n_algorithms": grouped.size(),
                "min_mean_seed_variance": grouped.min(),
                "max_mean_seed_variance": grouped.max(),
                "mean_mean_seed_variance": grouped.mean(),
            }
        ).reset_index()
        summary_display = pd.DataFrame(
            {
                "Environment": summary["environment"],
                "Algorithms": summary["n_algorithms"].astype(str),
                "Min mean seed var.": summary["min_mean_seed_variance"].map(lambda v: _f(v, 4)),
                "Max mean seed var.": summary["max_mean_seed_variance"].map(lambda v: _f(v, 4)),
                "Mean seed var.": summary["mean_mean_seed_variance"].map(lambda v: _f(v, 4)),
            }
        )
    return _table(
        "seed_variance",
        rows,
        display,
        summary=summary,
        summary_display=summary_display,
        missing=missing,
        notes=notes,
    )


# -- 6 -----------------------------------------------------------------------------------------------------------------


def _phase_mobility(ctx: _Context) -> Table:
    rows, display, missing = [], [], []
    fraction = ctx.options.top_fraction
    for land in sorted(ctx.landscapes, key=lambda x: (x.environment, x.algorithm, x.name)):
        complete = [p.phase for p in land.phases if p.complete]
        pairs = [(t, t + 1) for t in complete if t + 1 in complete]
        absent = [f"{t}→{t + 1}" for t in range(1, land.num_phases) if (t, t + 1) not in pairs]
        if absent:
            missing.append(f"{land.name}: transitions {', '.join(absent)} need both phases complete")
        if not pairs:
            continue
        row: dict[str, Any] = {**_ident(land), "top_q": 0}
        shown: dict[str, Any] = _ident_display(land)
        js, ds = [], []
        for a, b in pairs:
            ra, rb = land.phase_results(a), land.phase_results(b)
            common = sorted(set(ra["config_index"]) & set(rb["config_index"]))
            ra = ra.set_index("config_index").loc[common]
            rb = rb.set_index("config_index").loc[common]
            # u(λ) over every axis, min–max scaled after log where the axis is log: (log η, α) for the paper's plane
            coords = axis_unit_coordinates(
                {axis.name: ra[axis.name].to_numpy(float) for axis in land.axes},
                log=[axis.name for axis in land.axes if axis.log],
            )
            top_a = top_set(ra["value"].to_numpy(float), fraction)
            top_b = top_set(rb["value"].to_numpy(float), fraction)
            j = jaccard(top_a, top_b)
            d = centroid_drift(coords, top_a, top_b)
            row["top_q"] = int(len(top_a))
            row[f"jaccard_{a}_{b}"] = j
            row[f"drift_{a}_{b}"] = d
            shown[f"J {a}→{b}"] = _f(j, 3)
            shown[f"d {a}→{b}"] = _f(d, 3)
            js.append(j)
            ds.append(d)
        row["mean_jaccard"] = float(np.mean(js))
        row["mean_drift"] = float(np.mean(ds))
        shown["Mean Jaccard"] = _f(row["mean_jaccard"], 3)
        shown["Mean drift"] = _f(row["mean_drift"], 3)
        rows.append(row)
        display.append(shown)
    summary = summary_display = None
    if rows:
        frame = pd.DataFrame(rows)
        grouped = frame.groupby("environment")
        summary = pd.DataFrame(
            {
                "n_algorithms": grouped.size(),
                "mean_jaccard": grouped["mean_jaccard"].mean(),
                "mean_drift": grouped["mean_drift"].mean(),
            }
        ).reset_index()
        summary_display = pd.DataFrame(
            {
                "Environment": summary["environment"],
                "Algorithms": summary["n_algorithms"].astype(str),
                "Mean Jaccard overlap": summary["mean_jaccard"].map(lambda v: _f(v, 3)),
                "Mean centroid drift": summary["mean_drift"].map(lambda v: _f(v, 3)),
            }
        )
    wide = _d_dimensional(ctx.landscapes)
    extra = (
        "For a landscape with more axes, u(λ) min–max scales every axis (log where it is sampled on a log scale): "
        + "; ".join(f"{land.name}: ({_axes_text(land.axes, scaled=True)})" for land in wide)
        + "."
        if wide
        else ""
    )
    extra = _join(extra, _pinned_caption(ctx.landscapes))
    return _table(
        "phase_mobility",
        rows,
        display,
        summary=summary,
        summary_display=summary_display,
        missing=missing,
        caption_extra=extra,
    )


# -- 7 -----------------------------------------------------------------------------------------------------------------


def _subsampling(ctx: _Context) -> Table:
    rows, display, missing, notes = [], [], _no_target(ctx), []
    by_env: dict[str, list[tuple[LandscapeData, int]]] = {}
    for land, phase in _sorted(ctx.with_target()):
        by_env.setdefault(land.environment, []).append((land, phase))
    if not by_env:
        return _table("subsampling", rows, display, missing=missing)
    for env, members in by_env.items():
        if len(members) < 2:
            missing.append(f"{env}: subsampling stability compares ≥ 2 algorithms on one environment (has 1)")
            continue
        series = {}
        for land, phase in members:
            label = land.algorithm if sum(m[0].algorithm == land.algorithm for m in members) == 1 else land.name
            series[label] = land.phase_results(phase).set_index("config_index")["value"]
        common = sorted(set.intersection(*(set(s.index) for s in series.values())))
        phases = {phase for _, phase in members}
        if len(phases) > 1:
            notes.append(f"{env}: the algorithms are compared at different phases {sorted(phases)}")
        sizes = [q for q in ctx.options.subsample_sizes if q <= len(common)]
        skipped = [q for q in ctx.options.subsample_sizes if q > len(common)]
        if skipped:
            missing.append(f"{env}: subsample sizes {skipped} exceed the {len(common)} shared configurations")
        if not sizes or len(common) < 2:
            continue
        matched = {name: s.loc[common].to_numpy(float) for name, s in series.items()}
        result = subsampling_stability(
            matched, sizes=sizes, n_boot=ctx.options.subsample_boot, seed=ctx.options.subsample_seed, close_only=True
        )
        if result.empty:
            notes.append(f"{env}: every pair agrees in 100 % of subsamples at every q (no close pair)")
            continue
        for (better, worse), group in result.groupby(["better", "worse"], sort=False):
            agreement = dict(zip(group["q"], group["agreement"], strict=True))
            row = {
                "environment": env,
                "better": better,
                "worse": worse,
                "full_gap": float(group["full_gap"].iloc[0]),
                "n_configs": len(common),
                **{f"agreement_q{q}": agreement.get(q, math.nan) for q in sizes},
            }
            rows.append(row)
            display.append(
                {
                    "Environment": env,
                    "Close pair": f"{better} > {worse}",
                    **{f"Agreement at {q} configs": f"{agreement[q]:.1f}%" for q in sizes},
                }
            )
    return _table("subsampling", rows, display, missing=missing, notes=notes)


# -- 8, 9 --------------------------------------------------------------------------------------------------------------


def _raw_by_config(ctx: _Context, land: LandscapeData, phase: int) -> tuple[list[np.ndarray], np.ndarray, int]:
    results = land.phase_results(phase)
    vectors, alphas = [], []
    for _, row in results.iterrows():
        raw = ctx.raw_arrays(land, phase, row)
        if raw is not None:
            vectors.append(raw.adv_matched.reshape(-1))
            alphas.append(float(row["awr_temperature"]))
    return vectors, np.asarray(alphas), len(results)


def _wmax(ctx: _Context) -> Table:
    rows, display, missing = [], [], _no_target(ctx)
    grid = ctx.options.w_max_grid
    for land, phase in _sorted(ctx.with_target()):
        if not land.awr:  # the AWR weights' ESS and Top-5: not applicable to a DDPG+BC landscape
            row = {**_ident(land, phase), "n_configs": len(land.phase_results(phase))}
            row.update({f"{c}_w{w:g}": math.nan for c in ("ess", "top5", "saturation") for w in grid})
            rows.append(row)
            shown = _ident_display(land, phase)
            shown.update({f"{label} w_max={w:g}": NOT_APPLICABLE for label in ("ESS", "Top-5") for w in grid})
            display.append(shown)
            continue
        vectors, alphas, n = _raw_by_config(ctx, land, phase)
        if not vectors:
            missing.append(f"{land.name}: no raw arrays (A⁺ per configuration) for phase {phase}")
            continue
        if len(vectors) < n:
            missing.append(f"{land.name}: raw arrays of {n - len(vectors)}/{n} configurations missing (left out)")
        result = wmax_sensitivity(vectors, alphas, w_max_values=grid)
        row = {**_ident(land, phase), "n_configs": len(vectors)}
        shown = _ident_display(land, phase)
        for column, label in (("ess", "ESS"), ("top5", "Top-5"), ("saturation", "Sat")):
            for w in grid:
                value = float(result.loc[float(w), column])
                row[f"{column}_w{w:g}"] = value
                if column != "saturation":
                    shown[f"{label} w_max={w:g}"] = _f(value, 3)
        rows.append(row)
        display.append(shown)
    return _table("wmax", rows, display, missing=missing, caption_extra=_footnote(ctx.landscapes))


def _normalization(ctx: _Context) -> Table:
    rows, display, missing = [], [], _no_target(ctx)
    labels = {"raw": "Raw ESS", "zscore": "Z-score ESS", "clipped_std": "Clipped-std ESS", "rank": "Rank ESS"}
    methods = ("raw", "zscore", "clipped_std", "rank")
    assert set(methods) == set(NORMALIZATIONS)
    for land, phase in _sorted(ctx.with_target()):
        if not land.awr:  # ESS of AWR weights under each normalisation: not applicable to a DDPG+BC landscape
            rows.append(
                {
                    **_ident(land, phase),
                    "n_configs": len(land.phase_results(phase)),
                    **{f"ess_{m}": math.nan for m in methods},
                }
            )
            display.append({**_ident_display(land, phase), **{labels[m]: NOT_APPLICABLE for m in methods}})
            continue
        vectors, alphas, n = _raw_by_config(ctx, land, phase)
        if not vectors:
            missing.append(f"{land.name}: no raw arrays (A⁺ per configuration) for phase {phase}")
            continue
        if len(vectors) < n:
            missing.append(f"{land.name}: raw arrays of {n - len(vectors)}/{n} configurations missing (left out)")
        result = normalization_sensitivity(vectors, alphas, methods=methods, w_max=PAPER_W_MAX)
        row = {**_ident(land, phase), "n_configs": len(vectors)}
        row.update({f"ess_{m}": float(result.loc[m, "ess"]) for m in methods})
        rows.append(row)
        display.append({**_ident_display(land, phase), **{labels[m]: _f(result.loc[m, "ess"], 3) for m in methods}})
    return _table("normalization", rows, display, missing=missing, caption_extra=_footnote(ctx.landscapes))


# -- 10 ----------------------------------------------------------------------------------------------------------------


def _sampled_space(ctx: _Context) -> Table:
    rows, display, missing, notes = [], [], _no_target(ctx), []
    opts = ctx.options
    for land, phase in _sorted(ctx.with_target()):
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
        if not land.plane:
            _sampled_space_axes(ctx, land, phase, positive, rows, display)
            notes.extend(_partial_note(land, phase, len(results)))
            continue
        eta = positive["learning_rate"].to_numpy(float)
        alpha = positive["awr_temperature"].to_numpy(float)
        success = positive["value"].to_numpy(float)
        r2 = log_linear_r2(eta, alpha, success, n_boot=opts.r2_boot, seed=opts.seed)
        pd_result = partial_dependence_ranges(
            eta, alpha, success, n_trees=opts.n_trees, grid_points=opts.pd_grid, seed=opts.seed, n_jobs=opts.n_jobs
        )
        row = {**_ident(land, phase), "n_configs": len(positive)}
        for model in ("eta", "alpha", "main", "full"):
            row[f"r2_{model}"] = r2[model].r2
            row[f"r2_{model}_margin"] = r2[model].margin
        row["pd_range_eta"] = pd_result.eta_range
        row["pd_range_alpha"] = pd_result.alpha_range
        rows.append(row)
        display.append(
            {
                **_ident_display(land, phase),
                "R²_η": _pm(r2["eta"].r2, r2["eta"].margin),
                "R²_α": _pm(r2["alpha"].r2, r2["alpha"].margin),
                "R²_main": _pm(r2["main"].r2, r2["main"].margin),
                "R²_full": _pm(r2["full"].r2, r2["full"].margin),
                "PD range η": _f(pd_result.eta_range, 3),
                "PD range α": _f(pd_result.alpha_range, 3),
            }
        )
        notes.extend(_partial_note(land, phase, len(results)))
    wide = _d_dimensional(land for land, _ in ctx.with_target())
    extra = (
        "A landscape with more axes has one R² per axis (each axis standardised, on its log where it is sampled on "
        "a log scale; α on its log as above), R²_main over all axes and R²_full with every pairwise product, and a PD "
        "range per axis from one forest over all axes: "
        + "; ".join(f"{land.name}: ({_axes_text(land.axes)})" for land in wide)
        + "."
        if wide
        else ""
    )
    extra = _join(extra, _pinned_caption(land for land, _ in ctx.with_target()))
    return _table("sampled_space", rows, display, missing=missing, notes=notes, caption_extra=extra)


def _regression_log(land: LandscapeData) -> list[str]:
    """The axes table 10 fits on their log: η and α (the paper's log η, log α) and every extra axis sampled on a log
    scale."""
    return [axis.name for axis in land.axes if axis.log or axis.name == "awr_temperature"]


def _sampled_space_axes(
    ctx: _Context, land: LandscapeData, phase: int, rows_in: pd.DataFrame, rows: list[dict], display: list[dict]
) -> None:
    """Table 10's row of a d-dimensional landscape: R² per axis, main and full; a PD range per axis."""
    opts = ctx.options
    columns = {axis.name: rows_in[axis.name].to_numpy(float) for axis in land.axes}
    success = rows_in["value"].to_numpy(float)
    log = _regression_log(land)
    r2 = axis_r2(columns, success, log=log, n_boot=opts.r2_boot, seed=opts.seed)
    pd_result = axis_partial_dependence(
        columns, success, log=log, n_trees=opts.n_trees, grid_points=opts.pd_grid, seed=opts.seed, n_jobs=opts.n_jobs
    )
    row = {**_ident(land, phase), "n_configs": len(rows_in)}
    shown = _ident_display(land, phase)
    for model in [*columns, "main", "full"]:
        key = _r2_key(model)
        row[f"r2_{key}"] = r2[model].r2
        row[f"r2_{key}_margin"] = r2[model].margin
        label = model if model in ("main", "full") else land.axis(model).label
        shown[f"R²_{label}"] = _pm(r2[model].r2, r2[model].margin)
    for axis in land.axes:
        row[f"pd_range_{_r2_key(axis.name)}"] = pd_result.ranges[axis.name]
        shown[f"PD range {axis.label}"] = _f(pd_result.ranges[axis.name], 3)
    rows.append(row)
    display.append(shown)


# -- 11 ----------------------------------------------------------------------------------------------------------------


def _fanova(ctx: _Context) -> Table:
    rows, display, missing, partial = [], [], [], []
    summary_rows, summary_display = [], []
    for land in sorted(ctx.landscapes, key=lambda x: (x.environment, x.algorithm, x.name)):
        previous: dict[str, float] | None = None
        distances = []
        for phase in land.phases_with_results():
            results = land.phase_results(phase)
            values = results["value"].to_numpy(float)
            if len(results) < 2 or np.ptp(values) == 0:
                missing.append(f"{land.name} phase {phase}: fANOVA needs ≥ 2 configurations with differing success")
                previous = None
                continue
            if not land.plane:
                try:
                    row, shown, vector = _fanova_axes(ctx, land, phase, results, values, previous)
                except (ValueError, RuntimeError, ZeroDivisionError) as err:
                    missing.append(f"{land.name} phase {phase}: fANOVA failed ({err})")
                    previous = None
                    continue
                if math.isfinite(row["cosine_to_previous"]):
                    distances.append(row["cosine_to_previous"])
                partial.extend(_partial_note(land, phase, len(results)))
                rows.append(row)
                display.append(shown)
                previous = vector
                continue
            params = results[list(PARAM_NAMES)].reset_index(drop=True)
            try:
                importances = fanova_importances(params, values, seed=ctx.options.seed, normalize=False)
            except (ValueError, RuntimeError, ZeroDivisionError) as err:
                missing.append(f"{land.name} phase {phase}: fANOVA failed ({err})")
                previous = None
                continue
            interaction = max(0.0, 1.0 - sum(importances.values()))
            # The whole importance vector: both main effects and the interaction mass.
            vector = {**importances, "interaction": interaction}
            distance = math.nan if previous is None else cosine_distance(previous, vector)
            if math.isfinite(distance):
                distances.append(distance)
            partial.extend(_partial_note(land, phase, len(results)))
            rows.append(
                {
                    **_ident(land, phase),
                    "n_configs": len(results),
                    **{f"importance_{name}": importances[name] for name in PARAM_NAMES},
                    "interaction": interaction,
                    "cosine_to_previous": distance,
                }
            )
            display.append(
                {
                    **_ident_display(land, phase),
                    "Importance η": _f(importances["learning_rate"], 3),
                    "Importance α": _f(importances["awr_temperature"], 3),
                    "Interaction": _f(interaction, 3),
                    "Cos. dist. to previous": _f(distance, 3),
                }
            )
            previous = vector
        if distances:
            summary_rows.append(
                {
                    **_ident(land),
                    "mean_adjacent_cosine": float(np.mean(distances)),
                    "max_adjacent_cosine": max(distances),
                }
            )
            summary_display.append(
                {
                    **_ident_display(land),
                    "Mean adjacent cos. dist.": _f(np.mean(distances), 3),
                    "Max adjacent cos. dist.": _f(max(distances), 3),
                }
            )
    return _table(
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
    if not rows:
        return []
    done = {row["landscape"] for row in rows}
    plane = [land for land in lands if land.name in done and land.plane]
    notes = ["fANOVA over (log₁₀ η, α): the design samples η on a log scale"] if plane else []
    for land in lands:
        if land.name in done and not land.plane:
            notes.append(f"{land.name}: fANOVA over ({_axes_text(land.axes, scaled=True)}), each on its design scale")
    return notes


def _fanova_caption(lands: Sequence[LandscapeData]) -> str:
    if not _d_dimensional(lands):
        return _pinned_caption(lands)
    return _join(
        "A landscape with more axes gets the main effect of every axis, the pure pairwise interactions V_kl/V of the "
        "same forest (the frame has each pair; shown: their sum and the largest), interaction = 1 − Σ main effects as "
        "above, and the cosine distance over the vector of main effects, pairs and the higher-order rest.",
        _pinned_caption(lands),
    )


def _fanova_axes(
    ctx: _Context,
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
        **_ident(land, phase),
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
        **_ident_display(land, phase),
        **{f"Importance {land.axis(name).label}": _f(value, 3) for name, value in result.main.items()},
        "Pairwise": _f(result.pairwise, 3),
        "Top pair": "–" if top is None else f"{land.axis(top[0][0]).label}×{land.axis(top[0][1]).label} {top[1]:.3f}",
        "Interaction": _f(result.interaction, 3),
        "Cos. dist. to previous": _f(distance, 3),
    }
    return row, shown, vector


_BUILDERS: dict[str, Callable[[_Context], Table]] = {
    "final_landscape": _final_landscape,
    "compact_diagnostics": _compact_diagnostics,
    "phase_ess": _phase_ess,
    "advantage_rank": _advantage_rank,
    "seed_variance": _seed_variance,
    "phase_mobility": _phase_mobility,
    "subsampling": _subsampling,
    "wmax": _wmax,
    "normalization": _normalization,
    "sampled_space": _sampled_space,
    "fanova": _fanova,
}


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
    return _BUILDERS[key](_Context(landscapes, targets, options, raw))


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
    targets, notes = {}, []
    for land in landscapes:
        targets[land.name], why = land.target_phase(options.phase)
        notes.extend(why)
        notes.extend(f"{land.name}: {w}" for w in land.warnings)
    stored = StoredRawArrays(storage, artifact_store) if raw_arrays is None else None
    ctx = _Context(landscapes, targets, options, raw_arrays if raw_arrays is not None else stored)
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    built = {}
    # One BLAS thread: every matrix here is tiny (|C| ≈ 64), where BLAS threads only contend with each other.
    with threadpool_limits(1):
        for key in keys:
            start = time.perf_counter()
            built[key] = _BUILDERS[key](ctx)
            timings[f"table {TABLE_KEYS.index(key) + 1} {key}"] = time.perf_counter() - start
    if artifact_store is None and raw_arrays is None:
        for key in ("advantage_rank", "wmax", "normalization"):
            if key in built and built[key].empty:
                built[key].missing.append("no artifact store given (--artifacts): the raw arrays cannot be read")
    if stored is not None and stored.problems:
        notes.extend(f"raw arrays: {problem}" for problem in stored.problems)
    return Analysis(landscapes=landscapes, targets=targets, tables=built, options=options, notes=notes, timings=timings)
