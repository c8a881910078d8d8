"""Goal-discrimination diagnostics (FR-AUC, Gap, MRR) on hand-computed advantage arrays."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from gcrl_hpo.metrics.goal_discrimination import (
    future_random_separation,
    matched_ranks,
    mean_reciprocal_rank,
    random_mrr,
    split_cross_goal_matrix,
)

# ---------------------------------------------------------------------------------------------------------------------
# Future-vs-random separation


def test_future_random_separation_by_hand():
    # ΔA = [[1 − 0, 1 − 2], [0 − 0, 0 − (−1)]] = [[1, −1], [0, 1]]: two of four pairs > 0 (the tie does not count).
    result = future_random_separation([1.0, 0.0], [[0.0, 2.0], [0.0, -1.0]])
    assert result.fr_auc == pytest.approx(0.5)
    assert result.gap == pytest.approx(0.25)
    assert result.n_pairs == 4


def test_future_random_separation_with_one_random_goal_per_anchor():
    result = future_random_separation([2.0, 1.0, 0.0], [1.0, 3.0, -1.0])  # ΔA = [1, −2, 1]
    assert result.fr_auc == pytest.approx(2 / 3)
    assert result.gap == pytest.approx(0.0)


def test_future_random_separation_rejects_mismatched_shapes():
    with pytest.raises(ValueError):
        future_random_separation([1.0, 2.0], np.zeros((3, 4)))


# ---------------------------------------------------------------------------------------------------------------------
# Cross-goal ranking


def test_mrr_of_a_perfect_ranking_is_one():
    rng = np.random.default_rng(0)
    negatives = rng.normal(size=(8, 255))
    assert mean_reciprocal_rank(negatives.max(axis=1) + 1.0, negatives) == pytest.approx(1.0)


def test_mrr_by_hand():
    # Anchor 0 ranks first, anchor 1 third (both negatives above it): (1 + 1/3) / 2.
    matched, negatives = [3.0, 0.0], [[1.0, 2.0], [1.0, 2.0]]
    np.testing.assert_allclose(matched_ranks(matched, negatives), [1.0, 3.0])
    assert mean_reciprocal_rank(matched, negatives) == pytest.approx(2 / 3)


def test_mrr_tie_rules():
    matched, negatives = [1.0], [[1.0, 1.0, 0.0]]  # two ties, none above
    assert mean_reciprocal_rank(matched, negatives, ties="average") == pytest.approx(1 / 2)
    assert mean_reciprocal_rank(matched, negatives, ties="pessimistic") == pytest.approx(1 / 3)
    assert mean_reciprocal_rank(matched, negatives, ties="optimistic") == pytest.approx(1.0)
    assert mean_reciprocal_rank(matched, negatives, ties="expected") == pytest.approx((1 + 1 / 2 + 1 / 3) / 3)
    with pytest.raises(ValueError):
        mean_reciprocal_rank(matched, negatives, ties="first")  # type: ignore[arg-type]


def test_mrr_average_rank_matches_scipy_rankdata():
    rng = np.random.default_rng(1)
    negatives = rng.integers(0, 5, size=(50, 7)).astype(float)  # many ties
    matched = rng.integers(0, 5, size=50).astype(float)
    expected = [
        stats.rankdata(-np.concatenate([[m], row]), method="average")[0]
        for m, row in zip(matched, negatives, strict=True)
    ]
    np.testing.assert_allclose(matched_ranks(matched, negatives), expected)


def test_expected_tie_rule_gives_the_random_baseline_for_a_constant_critic():
    assert random_mrr(255) == pytest.approx(sum(1 / k for k in range(1, 257)) / 256)
    assert random_mrr(255) == pytest.approx(0.0239, abs=1e-4)
    assert mean_reciprocal_rank(np.zeros(4), np.zeros((4, 255)), ties="expected") == pytest.approx(random_mrr(255))


def test_split_cross_goal_matrix():
    matrix = np.arange(9.0).reshape(3, 3)
    matched, negatives = split_cross_goal_matrix(matrix)
    np.testing.assert_allclose(matched, [0.0, 4.0, 8.0])
    np.testing.assert_allclose(negatives, [[1.0, 2.0], [3.0, 5.0], [6.0, 7.0]])
    # Row i of this matrix increases with j, so the diagonal ranks 3rd, 2nd and 1st among 3 candidates.
    assert mean_reciprocal_rank(matched, negatives) == pytest.approx((1 / 3 + 1 / 2 + 1) / 3)
    with pytest.raises(ValueError):
        split_cross_goal_matrix(np.zeros((2, 3)))
