"""The containers of the analysis and what every table builder shares.

* the table keys, titles and captions (:data:`TABLE_KEYS`, :data:`TABLE_TITLES`), the diagnostic labels
  (:data:`DIAGNOSTIC_LABELS`) and the n/a marker of an AWR-only diagnostic (:data:`NOT_APPLICABLE`,
  :data:`AWR_ONLY_FOOTNOTE`);
* :class:`AnalysisOptions` (the paper's knobs), :class:`Table` (one table), :class:`Analysis` (what
  :func:`~gcrl_hpo.analysis.tables.analyze` returns);
* :class:`TableContext` (the loaded landscapes, their target phases and the cached raw arrays a builder reads) and
  the builders' common steps: :func:`make_table`, :func:`no_target`, :func:`partial_note`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.analysis.stored_raw_arrays import RawArraySource
from gcrl_hpo.metrics.diagnostic_names import TRAIN_ESS
from gcrl_hpo.metrics.robustness import PAPER_SUBSAMPLE_SIZES
from gcrl_hpo.metrics.sensitivity import PAPER_W_MAX_GRID
from gcrl_hpo.storage.raw_arrays import RawArrays

__all__ = [
    "AWR_ONLY_FOOTNOTE",
    "LEVELS_FOOTNOTE",
    "VALUE_FREE_FOOTNOTE",
    "DIAGNOSTIC_LABELS",
    "NOT_APPLICABLE",
    "TABLE_KEYS",
    "TABLE_TITLES",
    "Analysis",
    "AnalysisOptions",
    "Table",
    "TableContext",
    "make_table",
    "no_target",
    "partial_note",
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
    "low_ess": "ESS_l",
    "low_top5": "Top-5_l",
    "low_saturation": "Sat_l",
    "high_ess": "ESS_h",
    "high_top5": "Top-5_h",
    "high_saturation": "Sat_h",
}
#: The caption's note on HIQL's level columns (table 2, where a landscape is HIQL's).
LEVELS_FOOTNOTE = (
    "ESS_l, Top-5_l, Sat_l and ESS_h, Top-5_h, Sat_h: HIQL's two AWR levels on the probe, the low level's weights "
    "min{exp(α_l A_l), w_max} with A_l = V(s', w) − V(s, w) towards the subgoal w k steps ahead, the high level's "
    "with A_h = V(t, g⁺) − V(s, g⁺) from the subgoal target t towards the matched goal (n/a for one-level agents; "
    "HIQL's ESS, Top-5 and Sat are those of A = V(s', g⁺) − V(s, g⁺), as for GCIVL)."
)
#: What a table shows for a diagnostic that does not apply to the landscape (ESS, Top-5, Sat of a DDPG+BC landscape).
NOT_APPLICABLE = "n/a"
#: The footnote of every table that shows :data:`NOT_APPLICABLE` (appended once to its caption).
AWR_ONLY_FOOTNOTE = (
    "n/a: ESS, Top-5 and Sat (and every number derived from the AWR weights w = min{exp(α A), w_max}) apply only to "
    "AWR policy extraction; a DDPG+BC landscape weighs no samples, so they are not applicable there (FR-AUC, Gap and "
    "MRR apply to both)."
)
#: The footnote of a table with a landscape of an agent that learns no value (GCBC).
VALUE_FREE_FOOTNOTE = (
    "n/a: GCBC learns no value, so it has no advantage to probe: FR-AUC, Gap, MRR, ESS, Top-5 and Sat (and every "
    "number derived from them) do not apply to it."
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
    "(highest mean success), each the mean over the probe's validation batches.",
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
        phase: analyse this phase as "the final phase T" (``None``: see :mod:`gcrl_hpo.analysis.tables`).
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
    """The result of :func:`~gcrl_hpo.analysis.tables.analyze`: the landscapes read, the phase analysed as T for
    each, and the tables."""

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
                    "provenance": land.provenance,
                }
                for land in self.landscapes
            ],
            "phase": self.options.phase,
            "main_table": TABLE_KEYS[0],
            "tables": {key: table.to_dict() for key, table in self.tables.items()},
            "notes": list(self.notes),
            "missing": self.missing,
        }


# ---------------------------------------------------------------------------------------------------------------------
# What the builders share


@dataclass
class TableContext:
    """What a table builder reads: the loaded landscapes, the phase analysed as T for each (``None``: no phase with
    results), the options, and the raw arrays (read once per landscape, phase and configuration)."""

    landscapes: list[LandscapeData]
    targets: dict[str, int | None]
    options: AnalysisOptions
    raw: RawArraySource | None
    raw_cache: dict[tuple[str, int, int], RawArrays | None] = field(default_factory=dict)

    def raw_arrays(self, landscape: LandscapeData, phase: int, row: pd.Series) -> RawArrays | None:
        """The raw arrays of the configuration ``row`` of ``phase`` (``None`` where there are none)."""
        key = (landscape.name, phase, int(row["config_index"]))
        if key not in self.raw_cache:
            self.raw_cache[key] = None if self.raw is None else self.raw(landscape, phase, row)
        return self.raw_cache[key]

    def with_target(self) -> list[tuple[LandscapeData, int]]:
        """``(landscape, T)`` of every landscape with a phase to analyse."""
        return [(land, t) for land in self.landscapes if (t := self.targets.get(land.name)) is not None]


def make_table(key: str, rows: list[dict], display: list[dict], **extra: Any) -> Table:
    """The :class:`Table` ``key`` of the numeric ``rows`` and the formatted ``display`` rows (NaN shown as "–").

    ``extra`` are :class:`Table` fields, plus ``columns`` (the frame's columns, for a frame that may be empty) and
    ``caption_extra`` (appended to the table's caption)."""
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


def no_target(ctx: TableContext) -> list[str]:
    """A missing line for every landscape without a phase to analyse."""
    return [
        f"{land.name}: no phase with results to analyse" for land in ctx.landscapes if ctx.targets[land.name] is None
    ]


def partial_note(land: LandscapeData, phase: int, n: int) -> list[str]:
    """The note that ``phase`` of ``land`` is analysed on ``n`` of its design's configurations (none when on all)."""
    status = land.status(phase)
    if n < status.design_size:
        return [f"{land.name}: phase {phase} analysed on {n}/{status.design_size} configurations"]
    return []
