"""AWR concentration (paper, "Analysis Protocol"), for matched-goal advantages A_i = A(s_i, a_i, g_i⁺) of a batch of B
transitions:

* :func:`awr_weights` — w_i = min{exp(α A_i), w_max} (w_max = 100 in the paper);
* :func:`effective_sample_size` — ESS = (Σ_i w_i)² / (B Σ_i w_i²);
* :func:`top_mass` — Top5 = Σ_{i∈T_0.05} w_i / Σ_i w_i;
* :func:`saturation_mass` — Sat = Σ_i w_i 1[exp(α A_i) ≥ w_max] / Σ_i w_i.

:func:`awr_concentration` gives all three for one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcrl_hpo.metrics.arrays import as_vector

__all__ = [
    "PAPER_W_MAX",
    "Concentration",
    "awr_concentration",
    "awr_weights",
    "effective_sample_size",
    "saturation_mass",
    "top_count",
    "top_mass",
]

#: The trained AWR weight ceiling.
PAPER_W_MAX = 100.0


def awr_weights(adv: object, alpha: float, w_max: float = PAPER_W_MAX) -> np.ndarray:
    """``w_i = min{exp(α A_i), w_max}``, the clipped AWR weights.

    exp overflows to +inf for huge α A_i and is then clipped to exactly w_max, so a saturated weight equals w_max
    bit for bit (which :func:`saturation_mass` relies on).

    Args:
        adv: advantages A_i, any shape (``[B]`` for one batch). alpha: the AWR temperature α. w_max: the ceiling.

    Returns:
        Weights of the same shape as ``adv``.
    """
    if not w_max > 0:
        raise ValueError(f"w_max must be > 0, got {w_max}")
    values = np.asarray(adv, dtype=float)
    with np.errstate(over="ignore"):
        return np.minimum(np.exp(alpha * values), float(w_max))


def _weights(weights: object) -> np.ndarray:
    array = np.asarray(weights, dtype=float)
    if array.ndim == 0 or array.shape[-1] == 0:
        raise ValueError(f"weights must have a non-empty last axis, got shape {array.shape}")
    if np.isnan(array).any() or (array < 0).any():
        raise ValueError("weights must be non-negative and not NaN")
    return array


def effective_sample_size(weights: object) -> float | np.ndarray:
    """Normalised effective sample size ``ESS = (Σ_i w_i)² / (B Σ_i w_i²)`` over the last axis.

    ESS = 1 for equal weights and 1/B for a single non-zero weight. All-zero weights give NaN.

    Args:
        weights: ``[B]`` (a float comes back) or ``[..., B]`` (an array of ESS over the leading axes).
    """
    w = _weights(weights)
    b = w.shape[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        ess = np.sum(w, axis=-1) ** 2 / (b * np.sum(w**2, axis=-1))
    return float(ess) if np.ndim(ess) == 0 else ess


def top_count(n: int, fraction: float = 0.05) -> int:
    """|T_fraction| = ⌈fraction · n⌉ (at least 1): the size of the top set of :func:`top_mass`.

    The paper says "the largest 5 % of weights" without a rounding rule; we round up, as its top-10 % configuration
    sets do (q = ⌈0.10 · |C|⌉): 13 of B = 256 weights, 640 of the 12 800 of the w_max sweep. The product is rounded
    to 12 digits first so that e.g. 0.05 · 200 counts as exactly 10.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    return max(1, math.ceil(round(fraction * n, 12)))


def top_mass(weights: object, fraction: float = 0.05) -> float | np.ndarray:
    """Top-5 % weight mass ``Top5 = Σ_{i∈T_0.05} w_i / Σ_i w_i``, T_0.05 the ⌈0.05·B⌉ largest weights (last axis).

    Ties at the cut-off do not matter (the sum of the largest n values is the same whichever tied one is taken).

    Args:
        weights: ``[B]`` or ``[..., B]``. fraction: the top fraction (0.05 in the paper); see :func:`top_count`.

    Returns:
        A float in [fraction-ish, 1] (or an array over the leading axes); NaN for all-zero weights.
    """
    w = _weights(weights)
    n = top_count(w.shape[-1], fraction)
    top = -np.sort(-w, axis=-1)[..., :n]
    with np.errstate(invalid="ignore", divide="ignore"):
        mass = np.sum(top, axis=-1) / np.sum(w, axis=-1)
    return float(mass) if np.ndim(mass) == 0 else mass


def saturation_mass(weights: object, w_max: float = PAPER_W_MAX) -> float | np.ndarray:
    """Saturation mass ``Sat = Σ_i w_i 1[exp(α A_i) ≥ w_max] / Σ_i w_i`` (last axis).

    For weights from :func:`awr_weights` with the same ``w_max``, exp(α A_i) ≥ w_max holds exactly when w_i = w_max
    (w_i = min{exp(α A_i), w_max}), so the indicator is read off the weights as 1[w_i ≥ w_max].

    Args:
        weights: ``[B]`` or ``[..., B]`` clipped AWR weights. w_max: the ceiling they were clipped at.

    Returns:
        Sat ∈ [0, 1] (or an array over the leading axes); NaN for all-zero weights.
    """
    w = _weights(weights)
    with np.errstate(invalid="ignore", divide="ignore"):
        mass = np.sum(np.where(w >= w_max, w, 0.0), axis=-1) / np.sum(w, axis=-1)
    return float(mass) if np.ndim(mass) == 0 else mass


@dataclass(frozen=True)
class Concentration:
    """AWR concentration of one batch: ESS, Top-5 % mass and saturation mass."""

    ess: float
    top5: float
    saturation: float


def awr_concentration(adv: object, alpha: float, w_max: float = PAPER_W_MAX, fraction: float = 0.05) -> Concentration:
    """ESS, Top-5 mass and Sat of w = min{exp(α A), w_max} for matched-goal advantages ``adv [B]``."""
    weights = awr_weights(as_vector(adv, "adv"), alpha, w_max)
    return Concentration(
        ess=float(effective_sample_size(weights)),
        top5=float(top_mass(weights, fraction)),
        saturation=float(saturation_mass(weights, w_max)),
    )
