"""The paper's analysis: metrics as pure functions, the storage reader, the tables, the figures and the report.

Pure functions of numpy arrays and pandas frames (no storage, no plotting), exported here:

* :mod:`gcrl_hpo.analysis.breadth` — landscape breadth ρ_ε, mean/maximum success, seed variance;
* :mod:`gcrl_hpo.analysis.extraction` — extraction diagnostics (FR-AUC, Gap, MRR, ESS, Top-5 mass, saturation mass),
  w_max and advantage-normalisation sensitivity, advantage-rank stability;
* :mod:`gcrl_hpo.analysis.robustness` — phase-resolved correlation, phase mobility, subsampling stability,
  sampled-space sensitivity (R², partial dependence), fANOVA importances and their cosine distances, and their
  forms over every axis of a d-dimensional landscape (``axis_*``, :func:`fanova_decomposition`).

Built on them (imported by name, not from here):

* :mod:`gcrl_hpo.analysis.loading` — reading a landscape out of the storage (the only module here that reads it);
* :mod:`gcrl_hpo.analysis.tables` — the eleven tables of the paper from loaded landscapes (:func:`analyze`);
* :mod:`gcrl_hpo.analysis.figures`, :mod:`gcrl_hpo.analysis.report` — matplotlib figures, the report folder;
* :mod:`gcrl_hpo.analysis.publish` — metrics, notes and figures into the phase studies for optuna-dashboard;
* :mod:`gcrl_hpo.analysis.export` — the tidy per-member results frame (``gcrl_hpo.load_results``, ``gcrl-hpo export``);
* :mod:`gcrl_hpo.analysis.synthetic` — synthetic stored landscapes for tests and benchmarks.

The per-trial raw-array artifact's codec lives beside the diagnostics that write it, in
:mod:`gcrl_hpo.diagnostics_artifact`.
"""

from __future__ import annotations

from gcrl_hpo.analysis.breadth import (
    LandscapeBreadth,
    SeedVarianceSummary,
    config_means,
    epsilon_mass,
    landscape_breadth,
    max_success,
    mean_seed_variance,
    mean_success,
    seed_variance,
    seed_variance_summary,
    success_matrix,
)
from gcrl_hpo.analysis.extraction import (
    NORMALIZATIONS,
    PAPER_K,
    PAPER_W_MAX,
    PAPER_W_MAX_GRID,
    Concentration,
    FRSeparation,
    aggregate_diagnostic,
    awr_concentration,
    awr_weights,
    effective_sample_size,
    effective_temperature,
    euclidean_progress_oracle,
    future_random_separation,
    matched_ranks,
    mean_reciprocal_rank,
    normalization_sensitivity,
    normalize_advantages,
    oracle_rank_alignment,
    random_mrr,
    saturation_mass,
    seed_rank_stability,
    split_cross_goal_matrix,
    top_count,
    top_mass,
    wmax_sensitivity,
)
from gcrl_hpo.analysis.robustness import (
    PAPER_SUBSAMPLE_SIZES,
    R2_MODELS,
    AxisPartialDependence,
    FanovaDecomposition,
    PartialDependence,
    PhaseCorrelation,
    PhaseMobility,
    R2Estimate,
    SampledSpaceSensitivity,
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
    pearson,
    phase_importance_distances,
    phase_mobility,
    phase_resolved_correlation,
    sampled_space_sensitivity,
    subsampling_stability,
    top_set,
    unit_coordinates,
)

__all__ = [
    "NORMALIZATIONS",
    "PAPER_K",
    "PAPER_SUBSAMPLE_SIZES",
    "PAPER_W_MAX",
    "PAPER_W_MAX_GRID",
    "R2_MODELS",
    "AxisPartialDependence",
    "Concentration",
    "FRSeparation",
    "FanovaDecomposition",
    "LandscapeBreadth",
    "PartialDependence",
    "PhaseCorrelation",
    "PhaseMobility",
    "R2Estimate",
    "SampledSpaceSensitivity",
    "SeedVarianceSummary",
    "aggregate_diagnostic",
    "awr_concentration",
    "awr_weights",
    "axis_partial_dependence",
    "axis_r2",
    "axis_unit_coordinates",
    "centroid_drift",
    "config_means",
    "cosine_distance",
    "effective_sample_size",
    "effective_temperature",
    "epsilon_mass",
    "euclidean_progress_oracle",
    "fanova_decomposition",
    "fanova_importances",
    "future_random_separation",
    "jaccard",
    "landscape_breadth",
    "log_linear_r2",
    "matched_ranks",
    "max_success",
    "mean_reciprocal_rank",
    "mean_seed_variance",
    "mean_success",
    "normalization_sensitivity",
    "normalize_advantages",
    "oracle_rank_alignment",
    "partial_dependence_ranges",
    "pearson",
    "phase_importance_distances",
    "phase_mobility",
    "phase_resolved_correlation",
    "random_mrr",
    "sampled_space_sensitivity",
    "saturation_mass",
    "seed_rank_stability",
    "seed_variance",
    "seed_variance_summary",
    "split_cross_goal_matrix",
    "subsampling_stability",
    "success_matrix",
    "top_count",
    "top_mass",
    "top_set",
    "unit_coordinates",
    "wmax_sensitivity",
]
