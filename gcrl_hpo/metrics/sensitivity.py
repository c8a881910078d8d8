"""Sensitivity of the AWR-concentration diagnostics (paper, appendix "Robustness"), over the matched-goal advantages
A⁺(λ) of each configuration λ and its trained temperature α(λ):

* :func:`wmax_sensitivity` — ESS, Top-5 and Sat of w(λ; w_max)_i = min{exp(α(λ) A⁺(λ)_i), w_max} for each clipping
  ceiling w_max ∈ {20, 50, 100, 200}, averaged over configurations;
* :func:`normalize_advantages` and :func:`normalization_sensitivity` — ESS and Top-5 of
  min{exp(α_eff φ(A⁺(λ))), w_max} for each normalisation map φ (raw, z-score, rank, clipped-std), with
  α_eff = α(λ) for raw and 1 otherwise (:func:`effective_temperature`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import pandas as pd

from gcrl_hpo.metrics.arrays import as_vector
from gcrl_hpo.metrics.awr_concentration import (
    PAPER_W_MAX,
    awr_concentration,
    awr_weights,
    effective_sample_size,
    top_mass,
)

__all__ = [
    "NORMALIZATIONS",
    "PAPER_W_MAX_GRID",
    "effective_temperature",
    "normalization_sensitivity",
    "normalize_advantages",
    "wmax_sensitivity",
]

#: The clipping ceilings of the w_max sensitivity sweep.
PAPER_W_MAX_GRID: tuple[float, ...] = (20.0, 50.0, 100.0, 200.0)
#: The advantage normalisation maps φ of the normalisation sensitivity check.
NORMALIZATIONS: tuple[str, ...] = ("raw", "zscore", "rank", "clipped_std")

Normalization = Literal["raw", "zscore", "rank", "clipped_std"]


def _per_config(advantages: object, alphas: object) -> tuple[list[np.ndarray], np.ndarray]:
    """A⁺(λ) per configuration (a list of 1-D arrays, lengths may differ) and α(λ) as an array."""
    if isinstance(advantages, np.ndarray) and advantages.ndim == 2:
        vectors = [row for row in advantages]
    else:
        vectors = [np.ravel(np.asarray(a, dtype=float)) for a in advantages]  # type: ignore[union-attr]
    alpha = np.asarray(alphas, dtype=float).reshape(-1)
    if len(vectors) != alpha.size or alpha.size == 0:
        raise ValueError(f"{len(vectors)} advantage vectors but {alpha.size} temperatures")
    return [as_vector(v, "advantages[λ]") for v in vectors], alpha


def wmax_sensitivity(
    advantages: object,
    alphas: object,
    w_max_values: Sequence[float] = PAPER_W_MAX_GRID,
    fraction: float = 0.05,
    per_config: bool = False,
) -> pd.DataFrame:
    """ESS(λ; w_max) and Top-5(λ; w_max) recomputed for each clipping ceiling, averaged over configurations.

    For each configuration, A⁺(λ) is its matched-goal (diagonal) advantage vector with the seeds' and batches'
    diagonals concatenated (|A⁺(λ)| = B·K·M in the paper); w(λ; w_max)_i = min{exp(α(λ) A⁺(λ)_i), w_max}. Each
    summary cell is the mean over C of the per-configuration values. Sat (saturation mass) is reported too.

    Args:
        advantages: ``[N_configs, n]`` or a sequence of N_configs 1-D arrays (the concatenated A⁺(λ)).
        alphas: ``[N_configs]`` trained temperatures α(λ).
        w_max_values: the ceilings (paper: 20, 50, 100, 200).
        fraction: the top fraction of Top-5.
        per_config: return the per-(configuration, w_max) values instead of the means.

    Returns:
        Index ``w_max`` with columns ``ess``, ``top5``, ``saturation`` (means over C); with ``per_config`` a long
        frame with columns ``config`` (position in ``advantages``), ``w_max``, ``ess``, ``top5``, ``saturation``.
    """
    vectors, alpha = _per_config(advantages, alphas)
    rows = []
    for w_max in w_max_values:
        for index, (vector, a) in enumerate(zip(vectors, alpha, strict=True)):
            c = awr_concentration(vector, float(a), float(w_max), fraction)
            row = {"config": index, "w_max": float(w_max), "ess": c.ess, "top5": c.top5, "saturation": c.saturation}
            rows.append(row)
    frame = pd.DataFrame(rows)
    if per_config:
        return frame
    return frame.groupby("w_max", sort=False)[["ess", "top5", "saturation"]].mean()


# ---------------------------------------------------------------------------------------------------------------------
# Advantage normalisation


def normalize_advantages(adv: object, method: Normalization = "raw") -> np.ndarray:
    """The normalisation maps φ of the sensitivity check, applied to one configuration's A⁺ ``[n]``.

    * ``raw``: φ(A)_i = A_i.
    * ``zscore``: φ(A)_i = (A_i − μ)/σ.
    * ``rank``: φ(A)_i = rank_i(A)/(|A| − 1) ∈ [0, 1], with 0-based ranks (the smallest value 0, the largest
      |A| − 1) and tied values given their average rank (the paper does not say how ties are ranked).
    * ``clipped_std``: φ(A)_i = (clip(A_i, μ − 3σ, μ + 3σ) − μ̃)/σ̃, μ̃, σ̃ computed after the clip.

    μ, σ are the mean and the population standard deviation (ddof = 0; the paper does not say which). If σ (or σ̃)
    is 0 — all advantages equal — the z-score maps return zeros (equal weights), and ``rank`` of a single value
    returns 0.

    Args:
        adv: ``[n]`` advantages. method: ``raw``, ``zscore``, ``rank`` or ``clipped_std``.

    Returns:
        ``[n]`` normalised advantages (a new array).
    """
    values = as_vector(adv, "adv")
    if method == "raw":
        return values.copy()
    if method == "rank":
        if values.size == 1:
            return np.zeros(1)
        from scipy import stats  # imported here: the read-only commands load this module

        return (stats.rankdata(values, method="average") - 1.0) / (values.size - 1)
    if method in ("zscore", "clipped_std"):
        mu, sigma = values.mean(), values.std()
        if method == "clipped_std":
            values = np.clip(values, mu - 3.0 * sigma, mu + 3.0 * sigma)
            mu, sigma = values.mean(), values.std()
        if sigma == 0 or not np.isfinite(sigma):
            return np.zeros_like(values)
        return (values - mu) / sigma
    raise ValueError(f"method must be one of {', '.join(NORMALIZATIONS)}; got {method!r}")


def effective_temperature(method: Normalization, alpha: float) -> float:
    """α_eff: the trained α(λ) for ``raw``, 1 for the rescaling maps (they absorb the magnitude)."""
    if method not in NORMALIZATIONS:
        raise ValueError(f"method must be one of {', '.join(NORMALIZATIONS)}; got {method!r}")
    return float(alpha) if method == "raw" else 1.0


def normalization_sensitivity(
    advantages: object,
    alphas: object,
    methods: Sequence[str] = NORMALIZATIONS,
    w_max: float = PAPER_W_MAX,
    per_config: bool = False,
) -> pd.DataFrame:
    """ESS of min{exp(α_eff φ(A⁺(λ))), w_max} for each normalisation φ, averaged over configurations.

    Args:
        advantages: ``[N_configs, n]`` or a sequence of 1-D arrays (A⁺(λ) per configuration).
        alphas: ``[N_configs]`` trained α(λ) (used only by ``raw``; see :func:`effective_temperature`).
        methods: the maps (default all four). w_max: the ceiling (the trained 100).
        per_config: return per-(configuration, method) values instead of the means.

    Returns:
        Index ``method`` with columns ``ess``, ``top5`` (means over C), or the long per-configuration frame.
        (Rank normalisation gives ESS → 2(e − 1)/(e + 1) ≈ 0.924 for large n whatever the advantages.)
    """
    vectors, alpha = _per_config(advantages, alphas)
    rows = []
    for method in methods:
        for index, (vector, a) in enumerate(zip(vectors, alpha, strict=True)):
            phi = normalize_advantages(vector, method)  # type: ignore[arg-type]
            weights = awr_weights(phi, effective_temperature(method, float(a)), w_max)  # type: ignore[arg-type]
            rows.append(
                {
                    "config": index,
                    "method": method,
                    "ess": float(effective_sample_size(weights)),
                    "top5": float(top_mass(weights)),
                }
            )
    frame = pd.DataFrame(rows)
    if per_config:
        return frame
    return frame.groupby("method", sort=False)[["ess", "top5"]].mean()
