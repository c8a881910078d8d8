"""The Sobol design: determinism, bounds, the (0, m, 2)-net balance, and the paper's unit-to-domain mapping."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest
from scipy.stats import qmc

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


# ---------------------------------------------------------------------------------------------------------------------
# Designs in d dimensions.


def test_the_two_dimensional_design_is_unchanged():
    # The records the (η, α)-only design code stored (transcribed from it): same keys, same order, same numbers.
    records = [p.to_dict() for p in sobol_design(64, 0, PAPER_SPACE)]
    assert records[0] == {
        "index": 0,
        "unit": [0.8505854671820998, 0.9313660049811006],
        "learning_rate": 0.0025254679927618814,
        "awr_temperature": 27.940980149433017,
    }
    assert records[5] == {
        "index": 5,
        "unit": [0.01466833334416151, 0.4484861046075821],
        "learning_rate": 1.1446516361269304e-06,
        "awr_temperature": 13.454583138227463,
    }
    assert all(list(r) == ["index", "unit", "learning_rate", "awr_temperature"] for r in records)
    units = qmc.Sobol(d=2, scramble=True, seed=0).random_base2(6)
    for record, (u, v) in zip(records, units.tolist(), strict=True):
        assert record["learning_rate"] == min(max(10.0 ** (-6.0 + u * 4.0), 1e-6), 1e-2)
        assert record["awr_temperature"] == min(max(0.0 + v * 30.0, 0.0), 30.0)


def _space_3d() -> SearchSpace:
    return SearchSpace(
        Dimension(1e-5, 1e-3, log=True),
        Dimension(0.0, 10.0),
        extra={"batch_size": Dimension(256, 1024, type="int", step=256)},
    )


def test_a_three_dimensional_design_follows_the_mapping():
    design = sobol_design(8, 4, _space_3d())
    units = qmc.Sobol(d=3, scramble=True, seed=4).random_base2(3)
    np.testing.assert_array_equal(units[0], [0.8932768097147346, 0.10575353819876909, 0.08890080265700817])
    for point, (u, v, w) in zip(design, units.tolist(), strict=True):
        assert point.unit == (u, v, w)
        assert point.learning_rate == pytest.approx(10 ** (-5 + 2 * u), rel=1e-12)
        assert point.awr_temperature == pytest.approx(10 * v, rel=1e-12)
        assert point.values["batch_size"] == 256 + 256 * min(int(w * 4), 3)  # 4 grid values, a quarter of [0, 1) each
        assert isinstance(point.values["batch_size"], int)
    assert design[0].values["batch_size"] == 256 and design[1].values["batch_size"] == 1024  # w = 0.089, 0.794
    assert sorted(p.values["batch_size"] for p in design) == [256, 256, 512, 512, 768, 768, 1024, 1024]
    assert list(design[0].params) == ["learning_rate", "awr_temperature", "batch_size"]
    assert design[0].to_dict() == {"index": 0, "unit": list(design[0].unit), **design[0].params}


def test_int_mapping_by_hand():
    linear = Dimension(1, 3, type="int")  # 3 values, a third of [0, 1) each
    assert [map_unit(u, linear) for u in (0.0, 0.33, 0.34, 0.66, 0.67, 0.999, 1.0)] == [1, 1, 2, 2, 3, 3, 3]
    stepped = Dimension(256, 1024, type="int", step=256)
    assert [map_unit(u, stepped) for u in (0.0, 0.2499, 0.25, 0.5, 0.99, 1.0)] == [256, 256, 512, 768, 1024, 1024]
    log = Dimension(1, 100, log=True, type="int")  # round half up of 10^(2u)
    assert [map_unit(u, log) for u in (0.0, 0.25, 0.5, 0.75, 1.0)] == [1, 3, 10, 32, 100]  # 3.16…, 31.6…
    assert [map_unit(0.5 * math.log10(x), log) for x in (1.4, 1.6, 44.0, 46.0)] == [1, 2, 44, 46]


def test_int_axes_are_balanced_over_their_grid():
    space = SearchSpace(extra={"latent_dim": Dimension(1, 4, type="int")})
    design = sobol_design(64, 2, space)
    counts = np.bincount([p.values["latent_dim"] for p in design], minlength=5)[1:]
    assert counts.tolist() == [16, 16, 16, 16]


def test_a_design_that_repeats_a_configuration_is_refused():
    # Axes one ulp wide hold at most 2 × 2 distinct configurations; 8 points must repeat one.
    one_ulp = Dimension(1.0, math.nextafter(1.0, 2.0))
    with pytest.raises(SpecError, match="repeats a configuration") as info:
        sobol_design(8, 0, SearchSpace(one_ulp, one_ulp))
    assert info.value.field == "search_space" and "design.size" in str(info.value)


def test_stored_records_old_and_new_read_back():
    old = {"index": 0, "unit": [0.25, 0.5], "learning_rate": 1e-4, "awr_temperature": 3}
    point = DesignPoint.from_dict(old)
    assert point.to_dict() == {**old, "awr_temperature": 3.0} and point.params == {
        "learning_rate": 1e-4,
        "awr_temperature": 3.0,
    }
    design = sobol_design(4, 1, _space_3d())
    stored = json.loads(json.dumps([p.to_dict() for p in design]))
    assert design_from_dicts(stored) == design
    # The stored order of keys does not matter; values are typed by their field.
    shuffled = {"batch_size": 512.0, "awr_temperature": 1, "unit": [0.1, 0.2, 0.3], "learning_rate": 1e-4, "index": 0}
    read = DesignPoint.from_dict(shuffled)
    assert list(read.values) == ["learning_rate", "awr_temperature", "batch_size"]
    assert read.values["batch_size"] == 512 and isinstance(read.values["batch_size"], int)
    with pytest.raises(ValueError, match="3 unit coordinates for 2 axes"):
        DesignPoint.from_dict({**old, "unit": [0.1, 0.2, 0.3]})
    with pytest.raises(ValueError, match="unknown axis 'momentum'"):
        DesignPoint.from_dict({**old, "unit": [0.1, 0.2, 0.3], "momentum": 0.9})
    with pytest.raises(ValueError, match="lacks 'awr_temperature'"):
        DesignPoint.from_dict({"index": 0, "unit": [0.1], "learning_rate": 1e-4})


def test_sobol_unit_points_in_d_dimensions():
    units = sobol_unit_points(16, 3, d=5)
    assert units.shape == (16, 5)
    np.testing.assert_array_equal(units, qmc.Sobol(d=5, scramble=True, seed=3).random_base2(4))
    for coordinate in range(5):
        assert sorted(np.floor(units[:, coordinate] * 16).astype(int)) == list(range(16))
    with pytest.raises(ValueError, match="d=0"):
        sobol_unit_points(16, 3, d=0)


def test_enqueued_d_dimensional_points_become_trials():
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize")
    space = _space_3d()
    points = sobol_design(4, 0, space)
    for point in points:
        study.enqueue_trial(point.params)
    for point in points:
        trial = study.ask(space.distributions())
        assert trial.params == point.params
