"""w_max and advantage-normalisation sensitivity on hand-computed advantage arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcrl_hpo.metrics.awr_concentration import awr_weights, effective_sample_size
from gcrl_hpo.metrics.sensitivity import (
    effective_temperature,
    normalization_sensitivity,
    normalize_advantages,
    wmax_sensitivity,
)

# ---------------------------------------------------------------------------------------------------------------------
# w_max sensitivity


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
