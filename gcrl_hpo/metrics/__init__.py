"""Metrics: pure functions of numpy arrays and pandas frames (no storage, no plotting, no training).

Import them from their modules (importing this package loads none of them, so a command that needs one formula pays
for that module only):

* :mod:`gcrl_hpo.metrics.breadth` — landscape breadth ρ_ε, mean/maximum success, seed variance;
* :mod:`gcrl_hpo.metrics.extraction` — extraction diagnostics (FR-AUC, Gap, MRR, ESS, Top-5 mass, saturation mass),
  w_max and advantage-normalisation sensitivity, advantage-rank stability;
* :mod:`gcrl_hpo.metrics.robustness` — phase-resolved correlation, phase mobility, subsampling stability,
  sampled-space sensitivity (R², partial dependence), fANOVA importances and their cosine distances, and their
  forms over every axis of a d-dimensional landscape (``axis_*``, :func:`fanova_decomposition`).
"""
