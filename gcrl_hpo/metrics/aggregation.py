"""Aggregation of a per-batch diagnostic to one value per configuration: the paper's D̃(λ) = K⁻¹ Σ_k M⁻¹ Σ_m
D(λ, k, T, m) (:func:`aggregate_diagnostic`). The diagnostic-success scatter plots
(``gcrl_hpo.analysis.diagnostic_figures.diagnostic_scatter_figure``) take the same mean over the evaluated seeds
only, skipping a diverged seed's NaN, so they do not call this.
"""

from __future__ import annotations

import numpy as np

__all__ = ["aggregate_diagnostic"]


def aggregate_diagnostic(values: object) -> np.ndarray:
    """``D̃(λ) = K⁻¹ Σ_k M⁻¹ Σ_m D(λ, k, T, m)``: per-configuration mean of a per-batch diagnostic.

    Args:
        values: ``[N_configs, N_seeds, M]`` (or ``[N_configs, N_seeds]`` for one batch per seed).

    Returns:
        ``[N_configs]``. With equal M per seed the nested mean equals the plain mean over the trailing axes.
    """
    array = np.asarray(values, dtype=float)
    if array.ndim not in (2, 3):
        raise ValueError(f"values must be [N_configs, N_seeds(, M)], got {array.shape}")
    return array.reshape(array.shape[0], -1).mean(axis=1)
