"""Robustness and sensitivity analyses of the paper's appendix, as pure functions of arrays; one family per module.

* :mod:`.stability` — phase-resolved correlation (:func:`phase_resolved_correlation`, :func:`pearson`): mean/std of
  a per-(λ, k) diagnostic such as ESS_t(λ, k) and its Pearson r with two-sided p against
  R̃_t(λ, k) = R_t(λ, k)/max_λ' R_t(λ', k); phase mobility (:func:`top_set`, :func:`jaccard`,
  :func:`centroid_drift`, :func:`phase_mobility`): J_t = |T_t ∩ T_{t+1}|/|T_t ∪ T_{t+1}| of the top-10 % sets and
  the drift d_t of their centroids; subsampling stability (:func:`subsampling_stability`): agreement of method
  orderings on q ∈ {32, 48} configuration subsamples (1000 without replacement, ``np.random.default_rng(42)``).
* :mod:`.regression` — sampled-space sensitivity (:func:`log_linear_r2`, :func:`partial_dependence_ranges`,
  :func:`sampled_space_sensitivity`): R² of log-linear OLS fits with 2000-bootstrap margins and random-forest
  partial-dependence ranges (500 trees, √p features, 40 grid points); over every axis of a d-dimensional landscape
  :func:`axis_r2` (one R² per axis, R²_main over all, R²_full with every pairwise product) and
  :func:`axis_partial_dependence` (one PD range per axis).
* :mod:`.fanova` — per-phase importances with Optuna's :class:`optuna.importance.FanovaImportanceEvaluator`
  (:func:`fanova_importances`), main effects and pairwise interactions of every axis on Optuna's fANOVA forest
  (:func:`fanova_decomposition`), and the cosine distance between phases' importance vectors
  (:func:`cosine_distance`, :func:`phase_importance_distances`).
* :mod:`.inputs` — the input preparation these share: seed means S̄(λ), validated hyperparameter columns, log
  predictors, the min–max unit coordinates of the drift in (log η, α) (:func:`unit_coordinates`) and over every
  axis (:func:`axis_unit_coordinates`), and fANOVA's objective and log10 parameter columns.

For (η, α) each ``axis_*`` form and :func:`fanova_decomposition` equal their two-axis counterparts. Inputs are
seed-mean success vectors S̄_t(λ) ``[N_configs]`` (a ``[N_configs, N_seeds]`` matrix is averaged over seeds first),
per-configuration hyperparameters η(λ), α(λ) ``[N_configs]``, and for phase-indexed functions a leading phase axis.
"""

from __future__ import annotations

from gcrl_hpo.metrics.robustness.fanova import (
    FanovaDecomposition,
    cosine_distance,
    fanova_decomposition,
    fanova_importances,
    phase_importance_distances,
)
from gcrl_hpo.metrics.robustness.inputs import axis_unit_coordinates, unit_coordinates
from gcrl_hpo.metrics.robustness.regression import (
    R2_MODELS,
    AxisPartialDependence,
    PartialDependence,
    R2Estimate,
    SampledSpaceSensitivity,
    axis_partial_dependence,
    axis_r2,
    log_linear_r2,
    partial_dependence_ranges,
    sampled_space_sensitivity,
)
from gcrl_hpo.metrics.robustness.stability import (
    PAPER_SUBSAMPLE_SIZES,
    PhaseCorrelation,
    PhaseMobility,
    centroid_drift,
    jaccard,
    pearson,
    phase_mobility,
    phase_resolved_correlation,
    subsampling_stability,
    top_set,
)

__all__ = [
    "PAPER_SUBSAMPLE_SIZES",
    "R2_MODELS",
    "AxisPartialDependence",
    "FanovaDecomposition",
    "PartialDependence",
    "PhaseCorrelation",
    "PhaseMobility",
    "R2Estimate",
    "SampledSpaceSensitivity",
    "axis_partial_dependence",
    "axis_r2",
    "axis_unit_coordinates",
    "centroid_drift",
    "cosine_distance",
    "fanova_decomposition",
    "fanova_importances",
    "jaccard",
    "log_linear_r2",
    "partial_dependence_ranges",
    "pearson",
    "phase_importance_distances",
    "phase_mobility",
    "phase_resolved_correlation",
    "sampled_space_sensitivity",
    "subsampling_stability",
    "top_set",
    "unit_coordinates",
]
