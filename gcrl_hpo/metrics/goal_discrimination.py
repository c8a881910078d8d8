"""Goal discrimination of a critic's advantages (paper, "Analysis Protocol"): does A_alg(s_i, a_i, g) rank the matched
goal g_i⁺ of anchor (s_i, a_i) above its negative goals g_ij⁻?

* :func:`future_random_separation` — ΔA^FR_ij = A(s_i, a_i, g_i⁺) − A(s_i, a_i, g_ij⁻); FR-AUC = Pr(ΔA^FR > 0) and
  Gap = E[ΔA^FR];
* :func:`mean_reciprocal_rank` — MRR = B⁻¹ Σ_i 1/r_i, r_i the rank of g_i⁺ among the K + 1 candidates
  G_i = {g_i⁺} ∪ {g_ij⁻}_{j=1..K} (K = 255 in the paper); :func:`split_cross_goal_matrix` turns a B × B cross-goal
  advantage matrix (diagonal = matched goals) into exactly these inputs, with K = B − 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from gcrl_hpo.metrics.arrays import as_vector

__all__ = [
    "PAPER_K",
    "FRSeparation",
    "future_random_separation",
    "matched_ranks",
    "mean_reciprocal_rank",
    "random_mrr",
    "split_cross_goal_matrix",
]

#: Number of random goals per anchor in the paper's cross-goal ranking (256 candidates).
PAPER_K = 255

TieRule = Literal["average", "pessimistic", "optimistic", "expected"]


def _negatives(adv_matched: np.ndarray, adv_negatives: object, name: str) -> np.ndarray:
    negatives = np.asarray(adv_negatives, dtype=float)
    if negatives.ndim == 1:
        negatives = negatives[:, None]
    if negatives.ndim != 2 or negatives.shape[0] != adv_matched.shape[0] or negatives.shape[1] == 0:
        raise ValueError(f"{name} must be [B] or [B, K] with B = {adv_matched.shape[0]}, got {negatives.shape}")
    if np.isnan(negatives).any():
        raise ValueError(f"{name} holds NaN")
    return negatives


@dataclass(frozen=True)
class FRSeparation:
    """Future-vs-random separation: ``fr_auc`` = Pr(ΔA^FR > 0), ``gap`` = E[ΔA^FR], over ``n_pairs`` = B·K pairs."""

    fr_auc: float
    gap: float
    n_pairs: int


def future_random_separation(adv_future: object, adv_random: object) -> FRSeparation:
    """FR-AUC and Gap of ``ΔA^FR_ij = A_alg(s_i, a_i, g_i⁺) − A_alg(s_i, a_i, g_ij⁻)``.

    ``FR-AUC = Pr(ΔA^FR > 0)`` and ``Gap = E[ΔA^FR]``, both over all B·K (anchor, random goal) pairs. Each pair
    compares the same anchor (s_i, a_i) under its matched future goal and one of its random goals. Ties
    (ΔA^FR = 0) count as failures, as the strict inequality of the paper says (not as ½ as in a Mann–Whitney AUC).

    Args:
        adv_future: ``[B]`` matched-goal advantages A(s_i, a_i, g_i⁺).
        adv_random: ``[B, K]`` random-goal advantages A(s_i, a_i, g_ij⁻), or ``[B]`` for K = 1.

    Returns:
        :class:`FRSeparation`.
    """
    future = as_vector(adv_future, "adv_future")
    random = _negatives(future, adv_random, "adv_random")
    delta = future[:, None] - random
    return FRSeparation(fr_auc=float(np.mean(delta > 0)), gap=float(np.mean(delta)), n_pairs=int(delta.size))


def matched_ranks(adv_matched: object, adv_negatives: object, ties: TieRule = "average") -> np.ndarray:
    """Rank r_i of the matched goal g_i⁺ among the K + 1 candidates G_i, r_i = 1 the highest advantage.

    With n_>_i = #{j : A(g_ij⁻) > A(g_i⁺)} and n_=_i = #{j : A(g_ij⁻) = A(g_i⁺)}, ``ties`` picks
    ``"average"`` r_i = 1 + n_> + n_=/2 (the fractional rank, :func:`scipy.stats.rankdata`'s "average"),
    ``"pessimistic"`` r_i = 1 + n_> + n_=, ``"optimistic"`` r_i = 1 + n_>. (For ``"expected"`` see
    :func:`mean_reciprocal_rank`; its ranks here are the average ones.)

    Args:
        adv_matched: ``[B]``. adv_negatives: ``[B, K]`` (or ``[B]`` for K = 1).

    Returns:
        ``[B]`` float ranks in [1, K + 1].
    """
    matched = as_vector(adv_matched, "adv_matched")
    negatives = _negatives(matched, adv_negatives, "adv_negatives")
    greater = np.sum(negatives > matched[:, None], axis=1).astype(float)
    equal = np.sum(negatives == matched[:, None], axis=1).astype(float)
    if ties in ("average", "expected"):
        return 1.0 + greater + equal / 2.0
    if ties == "pessimistic":
        return 1.0 + greater + equal
    if ties == "optimistic":
        return 1.0 + greater
    raise ValueError(f"ties must be one of average, pessimistic, optimistic, expected; got {ties!r}")


def mean_reciprocal_rank(adv_matched: object, adv_negatives: object, ties: TieRule = "average") -> float:
    """``MRR = B⁻¹ Σ_{i=1}^{B} 1/r_i``, r_i the rank of g_i⁺ in G_i = {g_i⁺} ∪ {g_ij⁻}_{j=1..K} by A_alg(s_i, a_i, g).

    The paper uses K = 255 (256 candidates; a random ranking gives MRR ≈ H_256/256 ≈ 0.024, :func:`random_mrr`).
    The paper does not say how ties are ranked; the default ``"average"`` uses the fractional rank (see
    :func:`matched_ranks`). ``"expected"`` gives the expectation of 1/r_i under uniformly random tie-breaking,
    (n_= + 1)⁻¹ Σ_{k=0}^{n_=} 1/(1 + n_> + k), so a constant (goal-blind) advantage scores exactly the random
    baseline H_{K+1}/(K+1). Float advantages of a trained critic rarely tie, so the rules differ only for
    degenerate critics.

    Args:
        adv_matched: ``[B]`` matched-goal advantages. adv_negatives: ``[B, K]`` negative-goal advantages.
        ties: ``"average"`` (default), ``"pessimistic"``, ``"optimistic"`` or ``"expected"``.

    Returns:
        MRR ∈ (0, 1]; 1 for a perfect ranking.
    """
    if ties != "expected":
        return float(np.mean(1.0 / matched_ranks(adv_matched, adv_negatives, ties=ties)))
    matched = as_vector(adv_matched, "adv_matched")
    negatives = _negatives(matched, adv_negatives, "adv_negatives")
    greater = np.sum(negatives > matched[:, None], axis=1)
    equal = np.sum(negatives == matched[:, None], axis=1)
    # Σ_{k=0}^{n=} 1/(1 + n> + k) = H_{1 + n> + n=} − H_{n>}, with harmonic numbers from a cumulative sum.
    harmonic = np.concatenate([[0.0], np.cumsum(1.0 / np.arange(1, negatives.shape[1] + 2))])
    return float(np.mean((harmonic[1 + greater + equal] - harmonic[greater]) / (equal + 1)))


def random_mrr(k: int = PAPER_K) -> float:
    """MRR of a uniformly random ranking among K + 1 candidates: H_{K+1}/(K+1) (≈ 0.0239 for K = 255)."""
    if k < 0:
        raise ValueError(f"k must be ≥ 0, got {k}")
    return float(np.sum(1.0 / np.arange(1, k + 2)) / (k + 1))


def split_cross_goal_matrix(adv_matrix: object) -> tuple[np.ndarray, np.ndarray]:
    """Split a B × B cross-goal advantage matrix into matched and negative advantages.

    Entry (i, j) is A_alg(s_i, a_i, g_j) with g_i the matched (future) goal of anchor i, so the diagonal holds
    A(s_i, a_i, g_i⁺) and row i's off-diagonal entries are the K = B − 1 random goals of anchor i (the other anchors'
    goals). With B = 256 this is the paper's K = 255.

    Args:
        adv_matrix: ``[B, B]``.

    Returns:
        ``(adv_matched [B], adv_negatives [B, B−1])`` (the negatives keep their column order, the diagonal removed).
    """
    matrix = np.asarray(adv_matrix, dtype=float)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or matrix.shape[0] < 2:
        raise ValueError(f"adv_matrix must be square [B, B] with B ≥ 2, got {matrix.shape}")
    b = matrix.shape[0]
    off_diagonal = ~np.eye(b, dtype=bool)
    return np.diag(matrix).copy(), matrix[off_diagonal].reshape(b, b - 1)
