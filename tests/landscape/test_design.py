"""The Sobol design: determinism, bounds, the (0, m, 2)-net balance, and the paper's unit-to-domain mapping."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest

from gcrl_hpo.landscape.design import (
    DesignPoint,
    design_from_dicts,
    landscape_design,
    map_unit,
    sobol_design,
    sobol_unit_points,
)
from gcrl_hpo.landscape.spec import Dimension, SearchSpace, SpecError, spec_from_dict

PAPER_SPACE = SearchSpace()


def test_same_seed_same_design_other_seed_other_design():
    first = sobol_design(64, 0, PAPER_SPACE)
    assert first == sobol_design(64, 0, PAPER_SPACE)
    other = sobol_design(64, 1, PAPER_SPACE)
    assert [p.unit for p in other] != [p.unit for p in first]
    assert [p.index for p in first] == list(range(64))


def test_first_points_of_seed_zero_are_pinned():
    # Guards against a SciPy change of the stream behind `seed=` (stored designs keep their points regardless).
    units = sobol_unit_points(16, 0)
    np.testing.assert_allclose(units[0], [0.8505854671820998, 0.9313660049811006], rtol=0, atol=1e-15)
    np.testing.assert_allclose(units[1], [0.45156495552510023, 0.166936956346035], rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 7])
@pytest.mark.parametrize("m", [1, 3, 6])
def test_base_two_design_is_a_zero_m_two_net(seed, m):
    n = 2**m
    units = sobol_unit_points(n, seed)
    assert units.shape == (n, 2) and np.all((units >= 0) & (units < 1))
    for coordinate in (0, 1):  # one point in each of the 2^m intervals of width 2^-m, per coordinate
        assert sorted(np.floor(units[:, coordinate] * n).astype(int)) == list(range(n))
    for k in range(m + 1):  # one point in each elementary box of 2^-k × 2^-(m-k)
        boxes = {(int(u * 2**k), int(v * 2 ** (m - k))) for u, v in units}
        assert len(boxes) == n


def test_points_are_in_bounds_and_follow_the_mapping():
    space = SearchSpace(Dimension(1e-5, 1e-3, log=True), Dimension(2.0, 12.0, log=False))
    for point in sobol_design(32, 3, space):
        u_eta, u_alpha = point.unit
        assert 1e-5 <= point.learning_rate <= 1e-3 and 2.0 <= point.awr_temperature <= 12.0
        assert point.learning_rate == pytest.approx(10 ** (-5 + u_eta * 2), rel=1e-12)
        assert point.awr_temperature == pytest.approx(2.0 + u_alpha * 10.0, rel=1e-12)
        assert point.params == {"learning_rate": point.learning_rate, "awr_temperature": point.awr_temperature}


def test_mapping_formulas_by_hand():
    eta, alpha = PAPER_SPACE.learning_rate, PAPER_SPACE.awr_temperature
    assert map_unit(0.5, eta) == pytest.approx(1e-4, rel=1e-12)  # 10^(-6 + 0.5 · 4)
    assert map_unit(0.25, eta) == pytest.approx(1e-5, rel=1e-12)
    assert map_unit(0.25, alpha) == pytest.approx(7.5)  # 0 + 0.25 · 30
    assert map_unit(0.0, eta) == 1e-6 and map_unit(1.0, eta) == 1e-2  # clipped exactly onto the bounds
    assert map_unit(1.0, alpha) == 30.0
    assert map_unit(0.5, Dimension(1.0, 100.0, log=False)) == pytest.approx(50.5)
    assert map_unit(0.5, Dimension(1.0, 100.0, log=True)) == pytest.approx(10.0)


def test_log_scale_spreads_learning_rates_evenly_over_decades():
    rates = np.array([p.learning_rate for p in sobol_design(64, 0, PAPER_SPACE)])
    per_decade = np.histogram(np.log10(rates), bins=[-6, -5, -4, -3, -2])[0]
    assert per_decade.tolist() == [16, 16, 16, 16]


def test_design_sizes_must_be_powers_of_two():
    with pytest.raises(SpecError, match="power of two") as info:
        sobol_design(48, 0, PAPER_SPACE)
    assert info.value.field == "design.size"
    with pytest.raises(SpecError) as info:
        sobol_unit_points(16, -1)
    assert info.value.field == "design.sobol_seed"


def test_design_round_trips_through_json():
    points = sobol_design(8, 0, PAPER_SPACE)
    stored = json.loads(json.dumps([p.to_dict() for p in points]))
    assert design_from_dicts(stored) == points
    assert all(isinstance(v, float) for p in points for v in (*p.unit, p.learning_rate, p.awr_temperature))
    with pytest.raises(ValueError, match="index order"):
        design_from_dicts(stored[::-1])


def test_landscape_design_uses_the_specs_design_and_space():
    spec = spec_from_dict(
        {
            "name": "t",
            "agent": "gcivl",
            "dataset": "pointmaze-medium-navigate-v0",
            "design": {"size": 8, "sobol_seed": 5},
            "search_space": {"awr_temperature": {"high": 3.0}},
            "phases": {"steps": [10]},
        }
    )
    assert landscape_design(spec) == sobol_design(8, 5, spec.search_space)
    assert max(p.awr_temperature for p in landscape_design(spec)) <= 3.0


def test_enqueued_points_become_trials_with_the_spaces_distributions():
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize")
    points = sobol_design(4, 0, PAPER_SPACE)
    for point in points:
        study.enqueue_trial(point.params)
    distributions = PAPER_SPACE.distributions()
    assert distributions["learning_rate"].log and not distributions["awr_temperature"].log
    for point in points:
        trial = study.ask(distributions)
        assert trial.params == point.params
        assert math.isclose(trial.params["learning_rate"], point.learning_rate)


def test_design_point_from_dict_normalises_types():
    point = DesignPoint.from_dict({"index": 2, "unit": [0.5, 0.25], "learning_rate": 1e-4, "awr_temperature": 7})
    assert point == DesignPoint(2, (0.5, 0.25), {"learning_rate": 1e-4, "awr_temperature": 7.0})
    assert isinstance(point.awr_temperature, float) and point.learning_rate == 1e-4
