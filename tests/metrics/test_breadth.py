"""Landscape breadth on hand-made success matrices."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from gcrl_hpo.metrics.breadth import (
    config_means,
    epsilon_mass,
    landscape_breadth,
    max_success,
    mean_seed_variance,
    mean_success,
    seed_variance,
    seed_variance_summary,
    success_matrix,
)

# Seed means S̄ = [1.0, 0.95, 0.9, 0.85, 0.5].
SUCCESS = np.array([[1.0, 1.0], [1.0, 0.9], [0.9, 0.9], [0.8, 0.9], [0.5, 0.5]])


def test_config_means_average_over_seeds():
    np.testing.assert_allclose(config_means(SUCCESS), [1.0, 0.95, 0.9, 0.85, 0.5])
    np.testing.assert_allclose(config_means([0.2, 0.4]), [0.2, 0.4])


def test_epsilon_mass_counts_configurations_at_or_above_eps_times_max():
    assert epsilon_mass(SUCCESS, 0.9) == pytest.approx(3 / 5)  # 1.0, 0.95 and 0.9 (inclusive) reach 0.9
    assert epsilon_mass(SUCCESS, 0.8) == pytest.approx(4 / 5)
    assert epsilon_mass(SUCCESS, 1.0) == pytest.approx(1 / 5)
    assert epsilon_mass(SUCCESS, 0.0) == 1.0


def test_epsilon_mass_is_relative_to_the_best_configuration():
    scaled = SUCCESS * 0.1
    assert epsilon_mass(scaled, 0.9) == pytest.approx(3 / 5)
    assert epsilon_mass(scaled, 0.8) == pytest.approx(4 / 5)


def test_epsilon_mass_boundary_survives_rounding():
    # 0.9 * 0.8 == 0.7200000000000001 > 0.72 in floating point; the boundary value still counts.
    assert 0.9 * 0.8 > 0.72
    assert epsilon_mass([0.8, 0.72, 0.71], 0.9) == pytest.approx(2 / 3)


def test_epsilon_mass_all_zero_success_is_one():
    assert epsilon_mass(np.zeros((4, 3)), 0.9) == 1.0


def test_epsilon_mass_rejects_bad_input():
    with pytest.raises(ValueError):
        epsilon_mass(SUCCESS, 1.5)
    with pytest.raises(ValueError):
        epsilon_mass([[1.0, np.nan]], 0.9)
    with pytest.raises(ValueError):
        epsilon_mass(np.zeros((2, 2, 2)), 0.9)


def test_max_mean_and_breadth_summary():
    assert max_success(SUCCESS) == pytest.approx(1.0)
    assert mean_success(SUCCESS) == pytest.approx((1.0 + 0.95 + 0.9 + 0.85 + 0.5) / 5)
    breadth = landscape_breadth(SUCCESS)
    assert breadth.rho == {0.9: pytest.approx(0.6), 0.8: pytest.approx(0.8)}
    assert breadth.max_success == pytest.approx(1.0)
    assert breadth.mean_success == pytest.approx(0.84)
    assert breadth.n_configs == 5


def test_seed_variance_is_unbiased():
    success = np.array([[1.0, 0.0, 1.0, 0.0], [0.2, 0.2, 0.2, 0.2]])
    # Config 0: mean 0.5, squared deviations 4 · 0.25 = 1, divided by K − 1 = 3.
    np.testing.assert_allclose(seed_variance(success), [1 / 3, 0.0])
    assert mean_seed_variance(success) == pytest.approx(1 / 6)
    with pytest.raises(ValueError):
        seed_variance(np.ones((3, 1)))
    with pytest.raises(ValueError):
        seed_variance(np.ones(3))


def test_seed_variance_summary_over_algorithms():
    summary = seed_variance_summary({"crl": 0.001, "gciql": 0.004, "gcivl": 0.002, "qrl": 0.003})
    assert (summary.min, summary.max, summary.mean) == (0.001, 0.004, pytest.approx(0.0025))


def test_success_matrix_pivots_a_long_table():
    frame = pd.DataFrame(
        {"config": [1, 0, 1, 0], "seed": [0, 0, 1, 1], "success": [0.5, 0.1, 0.7, 0.3]},
    )
    matrix, configs, seeds = success_matrix(frame)
    np.testing.assert_allclose(matrix, [[0.1, 0.3], [0.5, 0.7]])
    assert list(configs) == [0, 1] and list(seeds) == [0, 1]
    with pytest.raises(ValueError):
        success_matrix(pd.concat([frame, frame.iloc[:1]]))
