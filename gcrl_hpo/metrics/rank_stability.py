"""Advantage-rank stability and oracle alignment (paper, appendix "Robustness"): Spearman rank correlations of learned
advantages on one shared batch of transitions.

* :func:`seed_rank_stability` — seed Spearman r, the mean of Spearman ρ(A_k, A_k') over the seed pairs (k, k');
* :func:`oracle_rank_alignment` — oracle Spearman r, Spearman ρ(A, A*) against an oracle advantage A*, such as
  :func:`euclidean_progress_oracle`'s A*(s, s', g) = ‖p(s) − p(g)‖₂ − ‖p(s') − p(g)‖₂.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from gcrl_hpo.metrics.arrays import as_vector

__all__ = [
    "euclidean_progress_oracle",
    "oracle_rank_alignment",
    "seed_rank_stability",
]


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    if np.all(x == x[0]) or np.all(y == y[0]):
        return float("nan")
    from scipy import stats  # imported here: the read-only commands load this module

    return float(stats.spearmanr(x, y).statistic)


def seed_rank_stability(adv_by_seed: object) -> float:
    """Seed Spearman r: the mean over seed pairs (k, k') of Spearman ρ(A_k, A_k') on the same transitions.

    The paper reports one "seed Spearman r" per algorithm measuring "stability across seeds" without the formula;
    we take the K seeds' advantage vectors A_k = A_alg,k(s_i, a_i, g_i) on one shared batch of B transitions and
    average the Spearman rank correlation over the K(K−1)/2 unordered pairs. A pair with a constant vector has no
    rank correlation and is skipped (NaN if all are).

    Args:
        adv_by_seed: ``[N_seeds, B]``, N_seeds ≥ 2.

    Returns:
        Mean pairwise Spearman r ∈ [−1, 1].
    """
    array = np.asarray(adv_by_seed, dtype=float)
    if array.ndim != 2 or array.shape[0] < 2 or array.shape[1] < 2:
        raise ValueError(f"adv_by_seed must be [N_seeds ≥ 2, B ≥ 2], got {array.shape}")
    values = [_spearman(array[k], array[j]) for k, j in combinations(range(array.shape[0]), 2)]
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def oracle_rank_alignment(adv: object, oracle_adv: object) -> float:
    """Oracle Spearman r: Spearman ρ between learned advantages and an oracle advantage on the same transitions.

    With ``adv`` of shape ``[N_seeds, B]`` the per-seed correlations are averaged (our choice; the paper gives one
    number per algorithm). The paper's oracle is a Euclidean maze-distance advantage, see
    :func:`euclidean_progress_oracle`.

    Args:
        adv: ``[B]`` or ``[N_seeds, B]`` learned advantages. oracle_adv: ``[B]``.
    """
    oracle = as_vector(oracle_adv, "oracle_adv")
    array = np.asarray(adv, dtype=float)
    rows = array[None, :] if array.ndim == 1 else array
    if rows.ndim != 2 or rows.shape[1] != oracle.size:
        raise ValueError(f"adv must be [B] or [N_seeds, B] with B = {oracle.size}, got {array.shape}")
    values = [_spearman(row, oracle) for row in rows]
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def euclidean_progress_oracle(position: object, next_position: object, goal: object) -> np.ndarray:
    """Euclidean oracle advantage A*(s, s', g) = ‖p(s) − p(g)‖₂ − ‖p(s') − p(g)‖₂ (one-step distance reduction).

    Args:
        position, next_position, goal: ``[B, d]`` positions (the xy of the agent and of the goal in AntMaze).

    Returns:
        ``[B]``; positive when the transition moves towards the goal.
    """
    p, q, g = (np.asarray(x, dtype=float) for x in (position, next_position, goal))
    if not (p.shape == q.shape == g.shape) or p.ndim != 2:
        raise ValueError(
            f"position, next_position and goal must share one [B, d] shape: {p.shape}, {q.shape}, {g.shape}"
        )
    return np.linalg.norm(p - g, axis=1) - np.linalg.norm(q - g, axis=1)
