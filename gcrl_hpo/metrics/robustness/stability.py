"""Phase-resolved correlation, phase mobility and subsampling stability: how the landscape's ordering moves.

* Phase-resolved correlation (:func:`phase_resolved_correlation`, :func:`pearson`): mean/std of a per-(λ, k)
  diagnostic such as ESS_t(λ, k) and its Pearson r with two-sided p against R̃_t(λ, k) = R_t(λ, k)/max_λ' R_t(λ', k).
* Phase mobility (:func:`top_set`, :func:`jaccard`, :func:`centroid_drift`, :func:`phase_mobility`):
  J_t = |T_t ∩ T_{t+1}|/|T_t ∪ T_{t+1}| of the top-10 % sets and the drift d_t of their centroids in the min–max
  normalised (log η, α) coordinates of :func:`~gcrl_hpo.metrics.robustness.inputs.unit_coordinates`.
* Subsampling stability (:func:`subsampling_stability`): agreement of method orderings on q ∈ {32, 48}
  configuration subsamples (1000 without replacement, ``np.random.default_rng(42)``).

Inputs are seed-mean success vectors S̄_t(λ) ``[N_configs]`` (a ``[N_configs, N_seeds]`` matrix is averaged over
seeds first), per-configuration hyperparameters η(λ), α(λ) ``[N_configs]``, and for phase-indexed functions a
leading phase axis.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import pandas as pd
from scipy import stats

from gcrl_hpo.metrics.robustness.inputs import hyper_values, seed_means, unit_coordinates

__all__ = [
    "PAPER_SUBSAMPLE_SIZES",
    "PhaseCorrelation",
    "PhaseMobility",
    "centroid_drift",
    "jaccard",
    "pearson",
    "phase_mobility",
    "phase_resolved_correlation",
    "subsampling_stability",
    "top_set",
]

#: Subsample sizes q of the subsampling-stability check.
PAPER_SUBSAMPLE_SIZES: tuple[int, ...] = (32, 48)


# ---------------------------------------------------------------------------------------------------------------------
# Phase-resolved correlation


def pearson(x: object, y: object) -> tuple[float, float]:
    """Pearson correlation r of ``x [n]`` and ``y [n]`` with its two-sided p-value (:func:`scipy.stats.pearsonr`).

    Returns ``(nan, nan)`` when n < 3 or either input is constant (r undefined).
    """
    a, b = np.asarray(x, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)
    if a.size != b.size:
        raise ValueError(f"x and y differ in length: {a.size} vs {b.size}")
    if a.size < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return float("nan"), float("nan")
    result = stats.pearsonr(a, b)
    return float(result.statistic), float(result.pvalue)


@dataclass(frozen=True)
class PhaseCorrelation:
    """One (algorithm, phase) cell: mean ± std of the diagnostic over the (λ, k) pairs, Pearson r and p, n pairs."""

    mean: float
    std: float
    r: float
    p: float
    n: int


def phase_resolved_correlation(diagnostic: object, returns: object, ddof: int = 0) -> PhaseCorrelation:
    """``r^(a,t) = corr({ESS_t(λ, k)}_{λ,k}, {R̃_t(λ, k)}_{λ,k})`` with ``R̃_t(λ, k) = R_t(λ, k)/max_λ' R_t(λ', k)``.

    The return is normalised per seed k by the best configuration's return with that seed; the correlation is the
    Pearson r over all N_configs·N_seeds pairs, with its two-sided p-value. A seed whose returns are all 0 has no
    normalised return (0/0); its pairs, and any pair with a non-finite value, are left out (the paper is silent).
    ``mean``/``std`` are over the same pairs (std with ``ddof``, default 0 = population; the paper does not say).

    Args:
        diagnostic: ``[N_configs, N_seeds]`` per-(configuration, seed) diagnostic, e.g. ESS_t(λ, k).
        returns: ``[N_configs, N_seeds]`` R_t(λ, k), the normalised goal-distance return of each cell.
        ddof: the delta degrees of freedom of ``std``.
    """
    d, r = np.asarray(diagnostic, dtype=float), np.asarray(returns, dtype=float)
    if d.ndim != 2 or d.shape != r.shape:
        raise ValueError(f"diagnostic and returns must share a [N_configs, N_seeds] shape, got {d.shape}, {r.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        normalised = r / np.nanmax(r, axis=0, keepdims=True)
    keep = np.isfinite(d) & np.isfinite(normalised)
    x, y = d[keep], normalised[keep]
    if x.size == 0:
        return PhaseCorrelation(float("nan"), float("nan"), float("nan"), float("nan"), 0)
    corr, p = pearson(x, y)
    std = float(x.std(ddof=ddof)) if x.size > ddof else float("nan")
    return PhaseCorrelation(mean=float(x.mean()), std=std, r=corr, p=p, n=int(x.size))


# ---------------------------------------------------------------------------------------------------------------------
# Phase mobility


def top_set(success: object, fraction: float = 0.10) -> np.ndarray:
    """``T_t = arg top-q_{λ∈C} S̄_t(λ)`` with ``q = ⌈fraction · |C|⌉`` (7 of 64 for the paper's 10 %).

    Ties at the cut-off (the paper is silent) go to the configuration with the lower index, so the set always has
    exactly q members and is deterministic.

    Args:
        success: ``[N_configs]`` seed means or ``[N_configs, N_seeds]``. fraction: the top fraction.

    Returns:
        The q configuration indices, sorted ascending.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    means = seed_means(success)
    q = max(1, math.ceil(round(fraction * means.size, 12)))
    order = np.argsort(-means, kind="stable")
    return np.sort(order[:q])


def jaccard(a: object, b: object) -> float:
    """``J = |A ∩ B| / |A ∪ B|`` of two index sets (any iterables of hashable labels); 1 for two empty sets."""
    set_a, set_b = set(np.asarray(a).reshape(-1).tolist()), set(np.asarray(b).reshape(-1).tolist())
    union = set_a | set_b
    return 1.0 if not union else len(set_a & set_b) / len(union)


def centroid_drift(coords: object, set_a: object, set_b: object) -> float:
    """``d = ‖ |T_a|⁻¹ Σ_{λ∈T_a} u(λ) − |T_b|⁻¹ Σ_{λ∈T_b} u(λ) ‖₂``: distance between two sets' centroids.

    Args:
        coords: ``[N_configs, d]`` coordinates u(λ) (:func:`~.inputs.unit_coordinates`,
            :func:`~.inputs.axis_unit_coordinates`).
        set_a, set_b: non-empty index sets T_a, T_b of configuration indices.
    """
    points = np.asarray(coords, dtype=float)
    index_a, index_b = np.asarray(set_a, dtype=int).reshape(-1), np.asarray(set_b, dtype=int).reshape(-1)
    if index_a.size == 0 or index_b.size == 0:
        raise ValueError("centroid_drift needs two non-empty sets")
    return float(np.linalg.norm(points[index_a].mean(axis=0) - points[index_b].mean(axis=0)))


@dataclass(frozen=True)
class PhaseMobility:
    """Phase mobility of one (algorithm, environment).

    Attributes:
        top_sets: T_t per phase (index arrays).
        jaccard: ``[N_phases − 1]`` J_t for t → t + 1.
        drift: ``[N_phases − 1]`` d_t for t → t + 1.
        mean_jaccard, mean_drift: their means over the transitions (what the paper's table averages).
    """

    top_sets: list[np.ndarray]
    jaccard: np.ndarray
    drift: np.ndarray
    mean_jaccard: float
    mean_drift: float


def phase_mobility(success_by_phase: object, eta: object, alpha: object, fraction: float = 0.10) -> PhaseMobility:
    """Jaccard overlap J_t and centroid drift d_t of the top-``fraction`` sets of adjacent phases.

    Args:
        success_by_phase: ``[N_phases, N_configs]`` seed means S̄_t(λ), or ``[N_phases, N_configs, N_seeds]``.
        eta, alpha: ``[N_configs]`` the configurations' η and α (the same design in every phase).
        fraction: the top fraction (10 % in the paper, q = ⌈0.1·|C|⌉).
    """
    array = np.asarray(success_by_phase, dtype=float)
    if array.ndim == 3:
        array = array.mean(axis=2)
    if array.ndim != 2 or array.shape[0] < 2:
        raise ValueError(f"success_by_phase must be [N_phases ≥ 2, N_configs(, N_seeds)], got {array.shape}")
    n = array.shape[1]
    coords = unit_coordinates(hyper_values(eta, n, "eta", positive=True), hyper_values(alpha, n, "alpha"))
    sets = [top_set(row, fraction) for row in array]
    j = np.array([jaccard(a, b) for a, b in zip(sets[:-1], sets[1:], strict=True)])
    d = np.array([centroid_drift(coords, a, b) for a, b in zip(sets[:-1], sets[1:], strict=True)])
    return PhaseMobility(top_sets=sets, jaccard=j, drift=d, mean_jaccard=float(j.mean()), mean_drift=float(d.mean()))


# ---------------------------------------------------------------------------------------------------------------------
# Subsampling stability


def subsampling_stability(
    success_by_algorithm: Mapping[str, object],
    sizes: Sequence[int] = PAPER_SUBSAMPLE_SIZES,
    n_boot: int = 1000,
    seed: int = 42,
    close_only: bool = True,
) -> pd.DataFrame:
    """``Agreement_q(a₁, a₂) = N_boot⁻¹ Σ_b 1[μ̂^(a₁,b) > μ̂^(a₂,b)] · 100 %`` for each method pair.

    μ^(a) = |C|⁻¹ Σ_λ S̄_T(λ) is the full-grid mean; each pair is oriented so that the full grid declares a₁ ≻ a₂
    (μ^(a₁) > μ^(a₂)); a pair with exactly equal full-grid means keeps the mapping's order. For each q the
    subsamples C^(b) ⊂ C, b = 1..N_boot, are drawn without replacement as ``rng.choice(|C|, q, replace=False)``
    from a generator ``np.random.default_rng(seed)`` created afresh for each q (so a size's result does not depend on
    which other sizes are asked for — the paper does not say whether one stream serves both sizes). The same index
    set serves every algorithm (the design is matched).

    "Close pairs" (the paper's table) are those that do not agree in 100 % of subsamples at some q; with
    ``close_only`` the pairs that agree in 100 % of subsamples at every q are omitted, as in the paper.

    Args:
        success_by_algorithm: ``{algorithm: S̄_T [N_configs]}`` (or ``[N_configs, N_seeds]``), equal N_configs.
        sizes: subsample sizes q (paper: 32 and 48). n_boot: subsamples per size (1000). seed: 42.
        close_only: keep only close pairs.

    Returns:
        One row per (pair, q): ``better``, ``worse``, ``q``, ``agreement`` (percent), ``full_gap`` = μ^(a₁) − μ^(a₂),
        ``close`` (whether the pair is close at some q).
    """
    names = list(success_by_algorithm)
    if len(names) < 2:
        raise ValueError("subsampling_stability needs at least two algorithms")
    matrix = np.stack([seed_means(success_by_algorithm[name], f"success[{name}]") for name in names])
    n = matrix.shape[1]
    full = matrix.mean(axis=1)
    subsample_means = {}
    for q in sizes:
        if not 1 <= q <= n:
            raise ValueError(f"subsample size {q} outside [1, {n}]")
        rng = np.random.default_rng(seed)
        index = np.stack([rng.choice(n, size=q, replace=False) for _ in range(n_boot)])
        subsample_means[q] = matrix[:, index].mean(axis=2)  # [N_algorithms, n_boot]
    rows = []
    for i, j in combinations(range(len(names)), 2):
        first, second = (j, i) if full[j] > full[i] else (i, j)
        for q in sizes:
            agreement = 100.0 * float(np.mean(subsample_means[q][first] > subsample_means[q][second]))
            rows.append(
                {
                    "better": names[first],
                    "worse": names[second],
                    "q": int(q),
                    "agreement": agreement,
                    "full_gap": float(full[first] - full[second]),
                }
            )
    frame = pd.DataFrame(rows, columns=["better", "worse", "q", "agreement", "full_gap"])
    frame["close"] = frame.groupby(["better", "worse"])["agreement"].transform(lambda s: bool((s < 100.0).any()))
    frame["close"] = frame["close"].astype(bool)
    if close_only:
        frame = frame[frame["close"]].reset_index(drop=True)
    return frame
