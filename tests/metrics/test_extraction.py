"""Extraction diagnostics on hand-computed advantage arrays."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats

from gcrl_hpo.metrics.extraction import (
    aggregate_diagnostic,
    awr_concentration,
    awr_weights,
    effective_sample_size,
    effective_temperature,
    euclidean_progress_oracle,
    future_random_separation,
    matched_ranks,
    mean_reciprocal_rank,
    normalization_sensitivity,
    normalize_advantages,
    oracle_rank_alignment,
    random_mrr,
    saturation_mass,
    seed_rank_stability,
    split_cross_goal_matrix,
    top_count,
    top_mass,
    wmax_sensitivity,
)

LN2 = math.log(2.0)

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


# ---------------------------------------------------------------------------------------------------------------------
# AWR concentration


def test_awr_weights_clip_at_w_max_without_overflow_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        weights = awr_weights([0.0, LN2, 10.0, 1e6], alpha=1.0, w_max=100.0)
    np.testing.assert_allclose(weights, [1.0, 2.0, 100.0, 100.0])
    assert weights[2] == 100.0 and weights[3] == 100.0  # exactly w_max
    np.testing.assert_allclose(awr_weights([LN2], alpha=2.0), [4.0])


def test_ess_of_equal_weights_is_one_and_of_one_weight_is_one_over_b():
    assert effective_sample_size(np.full(16, 3.0)) == pytest.approx(1.0)
    assert effective_sample_size([0.0, 0.0, 5.0, 0.0]) == pytest.approx(1 / 4)


def test_ess_by_hand_and_batched():
    # (1 + 1 + 2 + 0)² / (4 · (1 + 1 + 4)) = 16 / 24.
    assert effective_sample_size([1.0, 1.0, 2.0, 0.0]) == pytest.approx(2 / 3)
    batched = effective_sample_size(np.array([[1.0, 1.0, 2.0, 0.0], [1.0, 1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(batched, [2 / 3, 1.0])
    assert math.isnan(effective_sample_size(np.zeros(3)))
    with pytest.raises(ValueError):
        effective_sample_size([1.0, -1.0])


def test_top_count_rounds_up():
    assert top_count(256) == 13
    assert top_count(200) == 10
    assert top_count(12800) == 640
    assert top_count(3) == 1


def test_top_mass_by_hand():
    weights = np.arange(1.0, 21.0)  # B = 20: the top 5 % is the single largest weight
    assert top_mass(weights) == pytest.approx(20 / 210)
    assert top_mass(np.ones(100)) == pytest.approx(0.05)
    assert top_mass(weights, fraction=0.1) == pytest.approx((20 + 19) / 210)
    np.testing.assert_allclose(top_mass(np.stack([weights, np.ones(20)])), [20 / 210, 1 / 20])


def test_saturation_mass_by_hand():
    weights = awr_weights([0.0, LN2, 10.0, 20.0], alpha=1.0, w_max=100.0)  # [1, 2, 100, 100]
    assert saturation_mass(weights, 100.0) == pytest.approx(200 / 203)
    assert saturation_mass(awr_weights([0.0, LN2], 1.0, 100.0), 100.0) == 0.0


def test_awr_concentration_bundles_the_three_metrics():
    c = awr_concentration([0.0, 0.0, 0.0, math.log(400.0)], alpha=1.0, w_max=100.0)  # weights [1, 1, 1, 100]
    assert c.ess == pytest.approx(103**2 / (4 * 10003))
    assert c.top5 == pytest.approx(100 / 103)
    assert c.saturation == pytest.approx(100 / 103)


def test_wmax_sensitivity_by_hand():
    adv = np.array([[0.0, 0.0, 0.0, math.log(400.0)], [0.0, 0.0, 0.0, 0.0]])
    table = wmax_sensitivity(adv, alphas=[1.0, 5.0], w_max_values=(20, 200))
    ess_20 = (23**2 / (4 * 403) + 1.0) / 2  # weights [1, 1, 1, 20] and four 1s
    ess_200 = (203**2 / (4 * 40003) + 1.0) / 2
    assert list(table.index) == [20.0, 200.0]
    assert table.loc[20.0, "ess"] == pytest.approx(ess_20)
    assert table.loc[200.0, "ess"] == pytest.approx(ess_200)
    assert table.loc[20.0, "top5"] == pytest.approx((20 / 23 + 1 / 4) / 2)
    assert table.loc[200.0, "saturation"] == pytest.approx((200 / 203 + 0.0) / 2)  # exp(ln 400) ≥ 200 saturates
    assert table.loc[20.0, "saturation"] == pytest.approx((20 / 23 + 0.0) / 2)
    long = wmax_sensitivity(adv, alphas=[1.0, 5.0], w_max_values=(20, 200), per_config=True)
    assert len(long) == 4 and set(long.columns) >= {"config", "w_max", "ess", "top5", "saturation"}


def test_wmax_sensitivity_saturation_and_ragged_inputs():
    table = wmax_sensitivity([[0.0, math.log(400.0)], [0.0]], alphas=[1.0, 1.0], w_max_values=(200,))
    assert table.loc[200.0, "saturation"] == pytest.approx((200 / 201 + 0.0) / 2)
    with pytest.raises(ValueError):
        wmax_sensitivity([[0.0]], alphas=[1.0, 2.0])


# ---------------------------------------------------------------------------------------------------------------------
# Advantage normalisation


def test_normalizations_by_hand():
    adv = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(normalize_advantages(adv, "raw"), adv)
    z = math.sqrt(3 / 2)  # population std sqrt(2/3)
    np.testing.assert_allclose(normalize_advantages(adv, "zscore"), [-z, 0.0, z])
    np.testing.assert_allclose(normalize_advantages([10.0, 30.0, 20.0, 20.0], "rank"), [0.0, 1.0, 0.5, 0.5])
    np.testing.assert_allclose(normalize_advantages(np.full(5, 2.0), "zscore"), np.zeros(5))
    with pytest.raises(ValueError):
        normalize_advantages(adv, "minmax")  # type: ignore[arg-type]


def test_clipped_std_clips_at_three_sigma_then_restandardises():
    adv = np.concatenate([np.linspace(-1.0, 1.0, 99), [100.0]])
    mu, sigma = adv.mean(), adv.std()
    assert 100.0 > mu + 3 * sigma  # the outlier is clipped
    clipped = np.concatenate([np.linspace(-1.0, 1.0, 99), [mu + 3 * sigma]])
    expected = (clipped - clipped.mean()) / clipped.std()
    out = normalize_advantages(adv, "clipped_std")
    np.testing.assert_allclose(out, expected)
    assert out.mean() == pytest.approx(0.0, abs=1e-12) and out.std() == pytest.approx(1.0)
    assert out.max() < normalize_advantages(adv, "zscore").max()
    # Without outliers beyond 3σ, clipped-std equals the z-score.
    np.testing.assert_allclose(normalize_advantages([1.0, 2.0, 3.0], "clipped_std"), [-1.224744871, 0.0, 1.224744871])


def test_effective_temperature():
    assert effective_temperature("raw", 3.0) == 3.0
    assert effective_temperature("zscore", 3.0) == 1.0
    assert effective_temperature("rank", 3.0) == 1.0
    assert effective_temperature("clipped_std", 3.0) == 1.0


def test_rank_normalisation_collapses_ess_to_a_constant():
    rng = np.random.default_rng(0)
    adv = [rng.normal(size=12800) * 5, rng.exponential(size=12800)]
    table = normalization_sensitivity(adv, alphas=[3.0, 0.1])
    limit = 2 * (math.e - 1) / (math.e + 1)  # ESS of exp(U), U uniform on [0, 1]
    assert table.loc["rank", "ess"] == pytest.approx(limit, abs=1e-3)
    assert table.loc["rank", "ess"] == pytest.approx(0.924, abs=1e-3)
    raw = [float(effective_sample_size(awr_weights(a, alpha, 100.0))) for a, alpha in zip(adv, [3.0, 0.1], strict=True)]
    assert table.loc["raw", "ess"] == pytest.approx(np.mean(raw))
    assert list(table.index) == ["raw", "zscore", "rank", "clipped_std"]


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


def test_aggregate_diagnostic_is_the_seed_and_batch_mean():
    values = np.arange(12.0).reshape(2, 3, 2)
    np.testing.assert_allclose(aggregate_diagnostic(values), [2.5, 8.5])
