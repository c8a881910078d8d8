"""Advantage-rank stability and oracle alignment on hand-computed advantage arrays."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.metrics.rank_stability import euclidean_progress_oracle, oracle_rank_alignment, seed_rank_stability

# ---------------------------------------------------------------------------------------------------------------------
# Advantage-rank stability


def test_seed_rank_stability_by_hand():
    a = np.array([0.1, 0.5, 0.2, 0.9])
    assert seed_rank_stability([a, 2 * a + 1, a**3]) == pytest.approx(1.0)  # monotone transforms: ρ = 1
    assert seed_rank_stability([a, a, -a]) == pytest.approx((1 - 1 - 1) / 3)
    with pytest.raises(ValueError):
        seed_rank_stability([a])


def test_oracle_rank_alignment_and_euclidean_oracle():
    position = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    next_position = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    goal = np.array([[3.0, 0.0], [3.0, 0.0], [3.0, 0.0]])
    oracle = euclidean_progress_oracle(position, next_position, goal)
    np.testing.assert_allclose(oracle, [1.0, -1.0, 0.0])
    assert oracle_rank_alignment([5.0, -5.0, 0.0], oracle) == pytest.approx(1.0)
    assert oracle_rank_alignment([[5.0, -5.0, 0.0], [-5.0, 5.0, 0.0]], oracle) == pytest.approx(0.0)
    assert oracle_rank_alignment([-1.0, 1.0, 0.5], oracle) == pytest.approx(-1.0)
