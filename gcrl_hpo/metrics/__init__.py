"""Metrics: pure functions of numpy arrays and pandas frames (no storage, no plotting, no training).

Import them from their modules (importing this package loads none of them, so a command that needs one formula pays
for that module only):

* :mod:`gcrl_hpo.metrics.breadth` — landscape breadth ρ_ε, mean/maximum success, seed variance;
* :mod:`gcrl_hpo.metrics.diagnostic_names` — the names of the policy-extraction diagnostics (the keys of a trial's
  ``diagnostics``) and which apply only to AWR extraction;
* :mod:`gcrl_hpo.metrics.goal_discrimination` — goal discrimination of the advantages: FR-AUC, Gap, MRR;
* :mod:`gcrl_hpo.metrics.awr_concentration` — AWR-weight concentration: ESS, Top-5 mass, saturation mass;
* :mod:`gcrl_hpo.metrics.sensitivity` — w_max and advantage-normalisation sensitivity of the AWR concentration;
* :mod:`gcrl_hpo.metrics.rank_stability` — advantage-rank stability across seeds and alignment with an oracle;
* :mod:`gcrl_hpo.metrics.aggregation` — the paper's per-configuration mean D̃(λ) of a per-batch diagnostic;
* :mod:`gcrl_hpo.metrics.arrays` — the input validation the diagnostics' modules share;
* :mod:`gcrl_hpo.metrics.robustness` — phase-resolved correlation, phase mobility, subsampling stability,
  sampled-space sensitivity (R², partial dependence), fANOVA importances and their cosine distances, and their
  forms over every axis of a d-dimensional landscape (``axis_*``, :func:`fanova_decomposition`).
"""
