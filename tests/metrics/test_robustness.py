"""Robustness analyses on hand-made landscapes."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from gcrl_hpo.metrics.robustness import (
    centroid_drift,
    cosine_distance,
    fanova_importances,
    jaccard,
    log_linear_r2,
    partial_dependence_ranges,
    pearson,
    phase_importance_distances,
    phase_mobility,
    phase_resolved_correlation,
    sampled_space_sensitivity,
    subsampling_stability,
    top_set,
    unit_coordinates,
)


def design(n: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """η log-uniform on [1e-5, 1e-2], α uniform on [0.5, 10] (a stand-in for the Sobol design)."""
    u = np.random.default_rng(seed).random((n, 2))
    return 10.0 ** (-5.0 + 3.0 * u[:, 0]), 0.5 + 9.5 * u[:, 1]


# ---------------------------------------------------------------------------------------------------------------------
# Phase-resolved correlation


def test_pearson_matches_scipy_and_the_hand_value():
    x, y = [1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 1.0, 4.0, 3.0, 5.0]
    r, p = pearson(x, y)
    assert r == pytest.approx(0.8)  # Σ dx dy = 8, Σ dx² = Σ dy² = 10
    t = 0.8 * math.sqrt(3) / math.sqrt(1 - 0.64)
    assert p == pytest.approx(2 * stats.t.sf(t, df=3))
    reference = stats.pearsonr(x, y)
    assert (r, p) == (pytest.approx(reference.statistic), pytest.approx(reference.pvalue))
    assert all(math.isnan(v) for v in pearson([1.0, 1.0, 1.0], [1.0, 2.0, 3.0]))


def test_phase_resolved_correlation_normalises_returns_per_seed():
    returns = np.array([[1.0, 2.0, 0.0], [0.5, 1.0, 0.0], [0.25, 1.5, 0.0]])  # seed 2: all zero → left out
    normalised = np.array([[1.0, 1.0], [0.5, 0.5], [0.25, 0.75]])
    ess = 2.0 * np.column_stack([normalised, [9.0, 9.0, 9.0]])
    result = phase_resolved_correlation(ess, returns)
    assert result.n == 6
    assert result.r == pytest.approx(1.0)  # linear in R̃, although not in the raw R
    assert pearson(ess[:, :2].ravel(), returns[:, :2].ravel())[0] < 0.99
    assert result.mean == pytest.approx(2.0 * normalised.mean())
    assert result.std == pytest.approx(2.0 * normalised.std())
    reference = stats.pearsonr(ess[:, :2].ravel(), normalised.ravel())
    assert result.p == pytest.approx(reference.pvalue)


# ---------------------------------------------------------------------------------------------------------------------
# Phase mobility


def test_top_set_size_and_ties():
    assert len(top_set(np.arange(64.0))) == 7  # ⌈6.4⌉
    np.testing.assert_array_equal(top_set(np.arange(64.0)), np.arange(57, 64))
    assert len(top_set(np.arange(20.0))) == 2
    np.testing.assert_array_equal(top_set([1.0, 0.0, 1.0, 1.0, 0.5] + [0.0] * 15), [0, 2])  # ties → lower index


def test_jaccard_of_known_sets():
    assert jaccard([1, 2, 3], [2, 3, 4]) == pytest.approx(2 / 4)
    assert jaccard([1, 2], [1, 2]) == 1.0
    assert jaccard([1], [2]) == 0.0


def test_unit_coordinates_use_log_eta_and_linear_alpha():
    coords = unit_coordinates([1e-4, 1e-3, 1e-2], [1.0, 2.0, 5.0])
    np.testing.assert_allclose(coords, [[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]])
    np.testing.assert_allclose(unit_coordinates([1e-3, 1e-3], [1.0, 2.0])[:, 0], [0.0, 0.0])


def test_centroid_drift_of_known_points():
    coords = np.array([[0.0, 0.0], [0.2, 0.0], [0.1, 0.4], [0.3, 0.4]])
    # Centroids (0.1, 0) and (0.2, 0.4): distance sqrt(0.01 + 0.16).
    assert centroid_drift(coords, [0, 1], [2, 3]) == pytest.approx(math.sqrt(0.17))
    assert centroid_drift(coords, [0, 1], [1, 0]) == pytest.approx(0.0)


def test_phase_mobility_by_hand():
    eta = 10.0 ** np.linspace(-5, -2, 10)
    alpha = np.linspace(1.0, 10.0, 10)
    success = np.zeros((3, 10))
    success[0, 0] = success[1, 0] = success[2, 9] = 1.0  # q = 1: top sets {0}, {0}, {9}
    mobility = phase_mobility(success, eta, alpha)
    assert [s.tolist() for s in mobility.top_sets] == [[0], [0], [9]]
    np.testing.assert_allclose(mobility.jaccard, [1.0, 0.0])
    np.testing.assert_allclose(mobility.drift, [0.0, math.sqrt(2.0)])  # corner (0, 0) to corner (1, 1)
    assert mobility.mean_jaccard == pytest.approx(0.5)
    assert mobility.mean_drift == pytest.approx(math.sqrt(2.0) / 2)
    seeds = np.repeat(success[:, :, None], 5, axis=2)  # [N_phases, N_configs, N_seeds] works too
    np.testing.assert_allclose(phase_mobility(seeds, eta, alpha).drift, mobility.drift)


# ---------------------------------------------------------------------------------------------------------------------
# Subsampling stability


def test_subsampling_agreement_by_hand():
    # μ_A = 0.25 < μ_B = 0.3, so B ≻ A. A subsample beats B iff it holds config 0 and is small enough:
    # q = 1: Pr(config 0) = 1/4 → agreement 75 %; q = 2: A's mean is 0.5 with prob. 1/2 → 50 %; q = 4: 100 %.
    success = {"A": [1.0, 0.0, 0.0, 0.0], "B": [0.3, 0.3, 0.3, 0.3]}
    table = subsampling_stability(success, sizes=(1, 2, 4), n_boot=4000)
    assert set(zip(table["better"], table["worse"], strict=True)) == {("B", "A")}
    agreement = dict(zip(table["q"], table["agreement"], strict=True))
    assert agreement[1] == pytest.approx(75.0, abs=3.0)
    assert agreement[2] == pytest.approx(50.0, abs=3.0)
    assert agreement[4] == 100.0
    assert table["close"].all()
    assert table["full_gap"].iloc[0] == pytest.approx(0.05)


def test_subsampling_omits_pairs_that_always_agree():
    # μ_C = 1/64 > μ_B = 0.01; a subsample keeps C ahead iff it holds config 0: Pr = q/64 (50 % and 75 %).
    success = {"A": np.ones(64), "B": np.full(64, 0.01), "C": np.r_[1.0, np.zeros(63)]}
    table = subsampling_stability(success)
    assert set(zip(table["better"], table["worse"], strict=True)) == {("C", "B")}
    agreement = dict(zip(table["q"], table["agreement"], strict=True))
    assert sorted(agreement) == [32, 48]
    assert agreement[32] == pytest.approx(50.0, abs=5.0)
    assert agreement[48] == pytest.approx(75.0, abs=5.0)
    everything = subsampling_stability(success, close_only=False)
    assert len(everything) == 6
    assert everything.loc[everything["better"] == "A", "agreement"].eq(100.0).all()


def test_subsampling_is_deterministic_with_seed_42():
    rng = np.random.default_rng(3)
    success = {name: rng.random((64, 5)) * 0.1 + shift for name, shift in (("x", 0.0), ("y", 0.002), ("z", 0.001))}
    first = subsampling_stability(success, close_only=False)
    second = subsampling_stability(success, close_only=False)
    pd.testing.assert_frame_equal(first, second)
    # The protocol: np.random.default_rng(42), 1000 draws of rng.choice(64, q, replace=False), shared by methods.
    means = {name: value.mean(axis=1) for name, value in success.items()}
    gen = np.random.default_rng(42)
    index = [gen.choice(64, size=32, replace=False) for _ in range(1000)]
    row = first[(first["q"] == 32)].iloc[0]
    manual = 100 * np.mean([means[row["better"]][i].mean() > means[row["worse"]][i].mean() for i in index])
    assert row["agreement"] == pytest.approx(manual)
    other = subsampling_stability(success, close_only=False, seed=7)
    assert not np.array_equal(other["agreement"].to_numpy(), first["agreement"].to_numpy())


# ---------------------------------------------------------------------------------------------------------------------
# Sampled-space sensitivity


def test_r2_of_an_exactly_log_linear_function_is_one():
    eta, alpha = design(32)
    success = 0.4 + 0.05 * np.log(eta)
    r2 = log_linear_r2(eta, alpha, success, n_boot=200)
    for model in ("eta", "main", "full"):
        assert r2[model].r2 == pytest.approx(1.0)
        assert r2[model].margin == pytest.approx(0.0, abs=1e-9)
    assert r2["alpha"].r2 < 0.3
    interaction = np.log(eta) * np.log(alpha)
    assert log_linear_r2(eta, alpha, interaction, n_boot=10)["full"].r2 == pytest.approx(1.0)


def test_r2_by_hand():
    # log η = [0, 1, 2], S̄ = [0, 2, 1]: slope 1/2, residuals [−½, 1, −½], SS_res = 1.5, SS_tot = 2 → R² = 1/4.
    r2 = log_linear_r2(np.exp([0.0, 1.0, 2.0]), [1.0, 1.0, 1.0], [0.0, 2.0, 1.0], n_boot=50)
    assert r2["eta"].r2 == pytest.approx(0.25)
    assert r2["alpha"].r2 == pytest.approx(0.0)  # a constant α explains nothing
    assert r2["full"].r2 == pytest.approx(0.25)


def test_r2_bootstrap_margin_is_half_the_percentile_interval_and_deterministic():
    eta, alpha = design(64)
    rng = np.random.default_rng(1)
    success = np.clip(0.5 + 0.1 * np.log10(eta) + rng.normal(0, 0.1, size=64), 0, 1)
    first = log_linear_r2(eta, alpha, success)
    assert first == log_linear_r2(eta, alpha, success)
    est = first["eta"]
    assert est.margin == pytest.approx((est.high - est.low) / 2)
    assert est.low < est.r2 < est.high
    assert first["main"].r2 >= first["eta"].r2 and first["full"].r2 >= first["main"].r2


def test_partial_dependence_of_an_eta_only_function():
    eta, alpha = design(64)
    success = 1.0 / (1.0 + np.exp(-(np.log10(eta) + 3.5) * 3))  # depends on η only; range ≈ 0.98
    pd_ = partial_dependence_ranges(eta, alpha, success, n_trees=100)
    # A forest with √2 → 1 feature per split still splits on α at random, so PD_α is flat up to that noise only.
    assert pd_.eta_range > 0.7
    assert pd_.alpha_range < 0.2 * pd_.eta_range
    assert np.std(pd_.pd_alpha) < 0.05
    assert pd_.eta_grid.shape == pd_.pd_eta.shape == (40,)
    assert pd_.eta_grid[0] == pytest.approx(np.log(eta).min()) and pd_.eta_grid[-1] == pytest.approx(np.log(eta).max())
    again = partial_dependence_ranges(eta, alpha, success, n_trees=100)
    assert again.eta_range == pd_.eta_range and again.alpha_range == pd_.alpha_range


def test_sampled_space_sensitivity_bundles_both():
    eta, alpha = design(24)
    result = sampled_space_sensitivity(eta, alpha, np.log(alpha), n_boot=20, n_trees=20, grid_points=5)
    assert result.r2["alpha"].r2 == pytest.approx(1.0)
    assert result.partial_dependence.alpha_range > result.partial_dependence.eta_range
    assert result.partial_dependence.pd_alpha.shape == (5,)


# ---------------------------------------------------------------------------------------------------------------------
# fANOVA


def test_fanova_gives_the_dominant_parameter_and_sums_to_one():
    eta, alpha = design(64)
    params = pd.DataFrame({"learning_rate": eta, "awr_temperature": alpha})
    importances = fanova_importances(params, np.sin(np.log10(eta) * 2.0))
    assert list(importances) == ["learning_rate", "awr_temperature"]
    assert sum(importances.values()) == pytest.approx(1.0)
    assert importances["learning_rate"] > 0.9
    flipped = fanova_importances(params, alpha**2)
    assert flipped["awr_temperature"] > 0.9
    assert fanova_importances(params, alpha**2) == flipped  # deterministic for a fixed seed


def test_fanova_unnormalised_constant_and_validation():
    eta, alpha = design(32)
    params = pd.DataFrame({"learning_rate": eta, "awr_temperature": alpha, "fixed": np.ones(32)})
    raw = fanova_importances(params, np.log10(eta) + alpha / 10.0, normalize=False)
    assert raw["fixed"] == 0.0
    assert 0.0 < sum(raw.values()) <= 1.0 + 1e-9
    with pytest.raises(ValueError):
        fanova_importances(params, np.ones(5))


def test_cosine_distance_by_hand():
    assert cosine_distance([1.0, 0.0], [0.0, 1.0]) == pytest.approx(1.0)
    assert cosine_distance([1.0, 1.0], [2.0, 2.0]) == pytest.approx(0.0)
    assert cosine_distance([1.0, 0.0], [1.0, 1.0]) == pytest.approx(1 - 1 / math.sqrt(2))
    assert cosine_distance({"a": 1.0, "b": 0.0}, {"b": 1.0}) == pytest.approx(1.0)  # "a" missing → 0
    assert cosine_distance({"a": 0.6, "b": 0.4}, {"b": 0.4, "a": 0.6}) == pytest.approx(0.0)
    assert math.isnan(cosine_distance([0.0, 0.0], [1.0, 0.0]))


def test_phase_importance_distances_matrix():
    phases = [{"eta": 1.0, "alpha": 0.0}, {"eta": 1.0, "alpha": 1.0}, {"eta": 0.0, "alpha": 1.0}]
    matrix = phase_importance_distances(phases)
    d = 1 - 1 / math.sqrt(2)
    np.testing.assert_allclose(matrix, [[0.0, d, 1.0], [d, 0.0, d], [1.0, d, 0.0]])
    np.testing.assert_allclose(np.diag(matrix, 1), [d, d])


def test_fanova_integrates_the_learning_rate_over_its_log_scale():
    # y = 1[log10 η < −3.5] + u_α: over log η the step splits the range in half (variance 1/4), u_α is uniform on
    # [0, 1] (variance 1/12), so η's share is (1/4) / (1/4 + 1/12) = 3/4. On the raw η axis the step covers < 1 % of
    # the range and η would look unimportant.
    eta, alpha = design(64)
    params = pd.DataFrame({"learning_rate": eta, "awr_temperature": alpha})
    y = (np.log10(eta) < -3.5).astype(float) + (alpha - 0.5) / 9.5
    assert fanova_importances(params, y)["learning_rate"] == pytest.approx(0.75, abs=0.08)
    assert fanova_importances(params, y, log_params=())["learning_rate"] < 0.5


def test_fanova_interaction_mass_matches_a_closed_form_variance_split():
    # On the unit square (u_η = min–max log10 η, u_α) with centred x = u_η − ½, y = u_α − ½ (each variance 1/12):
    # f = x + √12·x·y has main-effect variance 1/12 for η, 0 for α and interaction variance 12/144 = 1/12, so the
    # unnormalised importances are (½, 0) and the interaction mass 1 − Σ = ½; f = x + 2y splits 1/12 : 4/12 = (0.2, 0.8)
    # with no interaction.
    from scipy.stats import qmc

    u = qmc.Sobol(2, scramble=True, seed=0).random(128)
    params = pd.DataFrame({"learning_rate": 10.0 ** (-6.0 + 4.0 * u[:, 0]), "awr_temperature": 30.0 * u[:, 1]})
    x, y = u[:, 0] - 0.5, u[:, 1] - 0.5
    half = fanova_importances(params, x + math.sqrt(12.0) * x * y, normalize=False)
    assert half["learning_rate"] == pytest.approx(0.5, abs=0.05)
    assert half["awr_temperature"] == pytest.approx(0.0, abs=0.05)
    assert 1.0 - sum(half.values()) == pytest.approx(0.5, abs=0.05)
    additive = fanova_importances(params, x + 2.0 * y, normalize=False)
    assert additive["learning_rate"] == pytest.approx(0.2, abs=0.05)
    assert additive["awr_temperature"] == pytest.approx(0.8, abs=0.05)
    assert 1.0 - sum(additive.values()) == pytest.approx(0.0, abs=0.05)
