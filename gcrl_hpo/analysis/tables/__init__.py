"""The paper's tables, built from the storage alone (one landscape, or a suite of several analysed together).

:func:`analyze` reads each landscape with :func:`~gcrl_hpo.analysis.loading.load_landscape` (the storage reader),
computes the metrics with the pure functions of :mod:`gcrl_hpo.metrics` and returns an :class:`Analysis`: one
:class:`Table` per table of the paper, each with a numeric ``frame`` (CSV/JSON), a formatted ``display`` in the
paper's layout (Markdown/LaTeX/console), an optional per-environment ``summary``, and the lists ``missing`` (what the
table needs and the storage does not hold yet) and ``notes`` (choices made, e.g. which phase stood in for an
unfinished final phase).

The modules:

* :mod:`.core` — the containers (:class:`Table`, :class:`Analysis`, :class:`AnalysisOptions`), the table keys,
  titles and captions, and the context every builder reads;
* :mod:`.formatting` — number and axis formatting, the identity columns and row order, shared caption pieces;
* :mod:`.breadth` — table 1; :mod:`.diagnostics` — tables 2, 3; :mod:`.advantages` — tables 4, 8, 9 (the raw
  arrays); :mod:`.variance` — tables 5, 6; :mod:`.robustness` — tables 7, 10, 11;
* :mod:`.build` — which builder makes which table, :func:`analyze` and :func:`build_table`.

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
maxima and means, seed variance and subsampling are over configurations and do not depend on the axes. An (η, α)
landscape gets the paper's two-axis forms: the best (η, α), centroids in (log η, α), R²_η, R²_α, R²_main, R²_full and
the PD ranges of η and α, and the importances of log η and α.

A pinned axis (``low == high`` in the spec: every configuration has that value) is not an axis of the analysis
(:attr:`~gcrl_hpo.analysis.loading.LandscapeData.axes` holds the swept ones): a landscape whose swept axes are not
exactly (η, α) — more axes, or η or α pinned, down to a single swept axis — takes the d-dimensional forms over its swept
axes, and tables 1, 6, 10 and 11 name its pinned values once in their caption (``α pinned at 10``).

A DDPG+BC landscape (``extractor = "ddpgbc"`` in its agent config) has no AWR weights: its ESS, Top-5 and Sat
(tables 2, 3, 8, 9) print :data:`NOT_APPLICABLE` and the table's caption says once that they apply only to AWR
(:data:`AWR_ONLY_FOOTNOTE`); FR-AUC, Gap and MRR print as usual.

Per-seed scalar diagnostics come from the trial attribute ``diagnostics`` (:data:`TrialAttr.DIAGNOSTICS`, keys
:data:`~gcrl_hpo.metrics.diagnostic_names.DIAGNOSTIC_NAMES`); the raw arrays (tables 4, 8, 9) from a per-trial artifact
found by :class:`~gcrl_hpo.analysis.stored_raw_arrays.StoredRawArrays` and decoded by :mod:`gcrl_hpo.storage.raw_arrays`
(or any :data:`~gcrl_hpo.analysis.stored_raw_arrays.RawArraySource`).
"""

from __future__ import annotations

from gcrl_hpo.analysis.tables.build import analyze, build_table, resolve_table_keys
from gcrl_hpo.analysis.tables.core import (
    AWR_ONLY_FOOTNOTE,
    DIAGNOSTIC_LABELS,
    NOT_APPLICABLE,
    TABLE_KEYS,
    TABLE_TITLES,
    VALUE_FREE_FOOTNOTE,
    Analysis,
    AnalysisOptions,
    Table,
)

__all__ = [
    "AWR_ONLY_FOOTNOTE",
    "DIAGNOSTIC_LABELS",
    "NOT_APPLICABLE",
    "TABLE_KEYS",
    "TABLE_TITLES",
    "VALUE_FREE_FOOTNOTE",
    "Analysis",
    "AnalysisOptions",
    "Table",
    "analyze",
    "build_table",
    "resolve_table_keys",
]
