"""AWR-concentration diagnostics (weights, ESS, Top-5, Sat) on hand-computed advantage arrays."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from gcrl_hpo.metrics.awr_concentration import (
    awr_concentration,
    awr_weights,
    effective_sample_size,
    saturation_mass,
    top_count,
    top_mass,
)

LN2 = math.log(2.0)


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
