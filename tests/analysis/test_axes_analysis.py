"""Landscapes in d dimensions: the generalised metrics against hand transcriptions of the paper's formulas, and the
tables, figures, export and dashboard note of a stored 4-axis synthetic landscape (η, α, batch_size, expectile)."""

from __future__ import annotations

import dataclasses
import math
from itertools import combinations
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from gcrl_hpo.analysis.export import RESULT_COLUMNS, results_frame
from gcrl_hpo.analysis.gp_fits import fit_gp_slice
from gcrl_hpo.analysis.landscape_figures import default_slice_axes, landscape_figure
from gcrl_hpo.analysis.loading import load_landscape
from gcrl_hpo.analysis.publish import phase_note
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
from gcrl_hpo.cli.analysis import _slice_axes
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.robustness import (
    axis_partial_dependence,
    axis_r2,
    axis_unit_coordinates,
    centroid_drift,
    fanova_decomposition,
    fanova_importances,
    log_linear_r2,
    partial_dependence_ranges,
    top_set,
    unit_coordinates,
)
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import VALUE_DIGITS

AXES = {"expectile": {"low": 0.5, "high": 0.99}, "batch_size": {"low": 64, "high": 1024, "log": True, "type": "int"}}
NAMES = ("learning_rate", "awr_temperature", "batch_size", "expectile")  # canonical order: batch_size first
LOGGED = ("learning_rate", "batch_size")
OPTIONS = AnalysisOptions(r2_boot=50, n_trees=30, pd_grid=6)


# ---------------------------------------------------------------------------------------------------------------------
# Pure functions


def _values(made) -> np.ndarray:
    """Phase 2's trial values as stored: seed-mean success rounded to the fraction it is (schema.trial_value)."""
    return np.round(made.success[1].mean(axis=1), VALUE_DIGITS)


def test_axis_unit_coordinates_scale_log_axes_on_their_log():
    columns = {"learning_rate": [1e-4, 1e-3, 1e-2], "awr_temperature": [0.0, 10.0, 30.0], "batch_size": [64, 128, 256]}
    u = axis_unit_coordinates(columns, log=["learning_rate", "batch_size"])
    # log: 128 is half way from 64 to 256 (a linear batch_size would give 1/3); α stays linear: 10/30
    np.testing.assert_allclose(u, [[0, 0, 0], [0.5, 1 / 3, 0.5], [1, 1, 1]])
    rng = np.random.default_rng(0)
    eta, alpha = 10 ** rng.uniform(-6, -2, 20), rng.uniform(0, 30, 20)
    two = axis_unit_coordinates({"learning_rate": eta, "awr_temperature": alpha}, log=["learning_rate"])
    np.testing.assert_array_equal(two, unit_coordinates(eta, alpha))  # the (η, α) table is unchanged
    # drift over three axes: centroids (0, 1/6, 0) of {0, 1} ... by hand
    assert centroid_drift(u, [0, 1], [2]) == pytest.approx(math.dist([0.25, 1 / 6, 0.25], [1, 1, 1]))


def _ols_r2(design: list[np.ndarray], y: np.ndarray) -> float:
    """R² of y on an intercept and the given predictors, by least squares (the paper's definition)."""
    x = np.column_stack([np.ones_like(y), *design])
    fitted = x @ np.linalg.lstsq(x, y, rcond=None)[0]
    return 1.0 - np.sum((y - fitted) ** 2) / np.sum((y - y.mean()) ** 2)


def _z(v):
    return (v - v.mean()) / v.std()


def test_axis_r2_is_one_fit_per_axis_then_all_axes_then_their_pairwise_products():
    rng = np.random.default_rng(3)
    n = 40
    columns = {
        "learning_rate": 10 ** rng.uniform(-6, -2, n),
        "awr_temperature": rng.uniform(0.5, 30, n),
        "batch_size": np.exp2(rng.integers(6, 11, n)).astype(float),
        "expectile": rng.uniform(0.5, 0.99, n),
    }
    log = ["learning_rate", "awr_temperature", "batch_size"]
    x = {k: _z(np.log(v)) if k in log else _z(v) for k, v in columns.items()}
    y = 0.4 * x["batch_size"] + 0.3 * x["expectile"] ** 2 + 0.2 * x["learning_rate"] * x["expectile"]
    y = y + rng.normal(0, 0.1, n)
    result = axis_r2(columns, y, log=log, n_boot=20, seed=0)
    for name in columns:
        assert result[name].r2 == pytest.approx(_ols_r2([x[name]], y)), name
    assert result["main"].r2 == pytest.approx(_ols_r2(list(x.values()), y))
    products = [x[a] * x[b] for a, b in combinations(x, 2)]
    assert result["full"].r2 == pytest.approx(_ols_r2([*x.values(), *products], y))
    # entered linearly, batch_size explains less of a log-linear effect: the log scaling matters here
    assert axis_r2(columns, y, log=log[:2], n_boot=0)["batch_size"].r2 < result["batch_size"].r2 - 0.02
    two = axis_r2({k: columns[k] for k in log[:2]}, y, log=log[:2], n_boot=100, seed=5)
    paper = log_linear_r2(columns["learning_rate"], columns["awr_temperature"], y, n_boot=100, seed=5)
    for mine, theirs in (("learning_rate", "eta"), ("awr_temperature", "alpha"), ("main", "main"), ("full", "full")):
        assert two[mine] == pytest.approx(paper[theirs])


def test_axis_partial_dependence_averages_the_forest_over_the_configurations():
    from sklearn.ensemble import RandomForestRegressor

    rng = np.random.default_rng(4)
    n = 30
    columns = {"learning_rate": 10 ** rng.uniform(-5, -2, n), "awr_temperature": rng.uniform(1, 30, n)}
    columns["expectile"] = rng.uniform(0.5, 0.99, n)
    y = np.sin(3 * columns["expectile"]) + 0.1 * np.log(columns["learning_rate"])
    log = ["learning_rate", "awr_temperature"]
    result = axis_partial_dependence(columns, y, log=log, n_trees=25, grid_points=5, seed=2)
    x = np.column_stack([np.log(columns["learning_rate"]), np.log(columns["awr_temperature"]), columns["expectile"]])
    forest = RandomForestRegressor(n_estimators=25, max_features="sqrt", random_state=2).fit(x, y)
    for k, name in enumerate(columns):  # PD_k(v) = |C|⁻¹ Σ_λ f(x(λ) with x_k = v), one v at a time
        grid = np.linspace(x[:, k].min(), x[:, k].max(), 5)
        curve = []
        for v in grid:
            probe = x.copy()
            probe[:, k] = v
            curve.append(forest.predict(probe).mean())
        np.testing.assert_allclose(result.curves[name], curve)
        assert result.ranges[name] == pytest.approx(np.ptp(curve))
    paper = partial_dependence_ranges(columns["learning_rate"], columns["awr_temperature"], y, 25, 5, seed=2)
    two = axis_partial_dependence({k: columns[k] for k in log}, y, log=log, n_trees=25, grid_points=5, seed=2)
    assert two.ranges == {"learning_rate": paper.eta_range, "awr_temperature": paper.alpha_range}


def test_fanova_main_effects_are_optunas_and_pairs_follow_the_anova_of_a_known_function():
    rng = np.random.default_rng(0)
    n = 64
    frame = pd.DataFrame(
        {
            "learning_rate": 10 ** rng.uniform(-6, -2, n),
            "awr_temperature": rng.uniform(0, 30, n),
            "batch_size": np.exp2(rng.integers(6, 11, n)).astype(float),
        }
    )
    y = np.sin(np.log10(frame["learning_rate"])) + 0.05 * frame["awr_temperature"] + rng.normal(0, 0.05, n)
    y = y + 0.3 * np.log2(frame["batch_size"]) * (frame["awr_temperature"] > 15)
    log = ["learning_rate", "batch_size"]
    mine = fanova_decomposition(frame, y, seed=1, log_params=log)
    optuna = fanova_importances(frame, y, seed=1, log_params=log, normalize=False)
    assert mine.main == pytest.approx(optuna, rel=1e-9)  # the same forest as Optuna's evaluator
    # y = a + 2b + 3ab on a uniform 8 × 8 grid over [-1, 1]²: Var a = 1/3, Var 2b = 4/3, Var 3ab = 1 (total 8/3), so
    # the fractions are 0.125, 0.5 and 0.375; c is noise-free and irrelevant.
    g = np.linspace(-1, 1, 8)
    a, b = (m.ravel() for m in np.meshgrid(g, g))
    grid = pd.DataFrame({"a": a, "b": b, "c": np.random.default_rng(1).uniform(0, 1, 64)})
    result = fanova_decomposition(grid, a + 2 * b + 3 * a * b, seed=0, log_params=())
    assert result.main["a"] == pytest.approx(0.125, abs=0.05)
    assert result.main["b"] == pytest.approx(0.5, abs=0.06)
    assert result.pairs[("a", "b")] == pytest.approx(0.375, abs=0.06)
    assert result.main["c"] < 0.03 and result.pairs[("a", "c")] < 0.03 and result.pairs[("b", "c")] < 0.03
    assert result.interaction == pytest.approx(1 - sum(result.main.values()))
    assert result.higher_order == pytest.approx(max(0.0, result.interaction - result.pairwise))


def test_the_gp_slice_holds_the_other_axes_at_the_given_values():
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 1, (60, 3))
    values = points[:, 0] + 2.0 * points[:, 2]  # axis 1 does nothing
    bounds = np.array([[0.0, 1.0]] * 3)
    surface = fit_gp_slice(points, values, bounds, (0, 1), np.array([0.0, 0.0, 0.8]), grid=5)
    expected = surface.x[None, :] + 1.6 + 0.0 * surface.y[:, None]  # x + 2 · 0.8 on the slice
    np.testing.assert_allclose(surface.z, expected, atol=0.1)
    other = fit_gp_slice(points, values, bounds, (0, 2), np.array([0.0, 0.3, 0.0]), grid=5)
    np.testing.assert_allclose(other.z, other.x[None, :] + 2 * other.y[:, None], atol=0.1)


# ---------------------------------------------------------------------------------------------------------------------
# A stored 4-axis landscape


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("axes")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    made = build_synthetic_landscape(url, "d4", n_configs=16, n_phases=2, n_seeds=2, axes=AXES)
    build_synthetic_landscape(url, "plane", n_configs=16, n_phases=2, n_seeds=2)
    analysis = analyze(open_storage(url), ["d4", "plane"], OPTIONS, tables=["1", "6", "10", "11"])
    return url, made, analysis


def _row(analysis, key, name):
    (row,) = [r for r in analysis.tables[key].frame.to_dict("records") if r["landscape"] == name]
    return row


def _shown(analysis, key, name):
    (row,) = [r for r in analysis.tables[key].display.to_dict("records") if r["Landscape"] == name]
    return row


def test_synthetic_writes_the_axes_contract_and_keeps_the_plane(stored):
    url, made, _ = stored
    land = load_landscape(open_storage(url), "d4")
    assert land.axis_names == NAMES and [a.log for a in land.axes] == [True, False, True, False]
    assert land.axis("batch_size").integer
    record = land.record.phase(1).design[3]
    assert set(record) == {"index", "unit", *NAMES} and len(record["unit"]) == 4
    rows = land.phase_results(1)
    for name in NAMES:
        np.testing.assert_allclose(rows[name], made.params[name][rows["config_index"]])
    assert made.units.shape == (16, 4)
    plane = load_landscape(open_storage(url), "plane")
    assert plane.axis_names == ("learning_rate", "awr_temperature") and plane.extra_axes == ()
    assert "batch_size" not in plane.results.columns


def test_final_table_names_the_best_configuration_on_every_axis(stored):
    _, made, analysis = stored
    row = _row(analysis, "final_landscape", "d4")
    best = row["best_config"]
    means = _values(made)
    assert means[best] == means.max()
    assert row["best_expectile"] == pytest.approx(made.params["expectile"][best])
    assert row["best_batch_size"] == made.params["batch_size"][best]
    shown = _shown(analysis, "final_landscape", "d4")
    text = shown["Best config (η, α, batch_size, expectile)"]
    assert text.startswith(f"{best} (") and f", {int(made.params['batch_size'][best])}, " in text
    assert "Best config (η, α)" in _shown(analysis, "final_landscape", "plane")  # the plane prints as before


def test_mobility_drift_is_over_every_axis_min_max_scaled_with_log_axes_logged(stored):
    _, made, analysis = stored
    u = []
    for name in NAMES:  # the paper's u(λ), one column per axis; log where the design is log
        v = np.log(made.params[name]) if name in LOGGED else made.params[name]
        u.append((v - v.min()) / (v.max() - v.min()))
    u = np.column_stack(u)
    top_1, top_2 = top_set(made.success[0]), top_set(made.success[1])
    expected = np.linalg.norm(u[top_1].mean(axis=0) - u[top_2].mean(axis=0))
    assert _row(analysis, "phase_mobility", "d4")["drift_1_2"] == pytest.approx(expected)
    assert "log₁₀ batch_size" in analysis.tables["phase_mobility"].caption


def test_sampled_space_has_an_r2_and_a_pd_range_per_axis(stored):
    _, made, analysis = stored
    row = _row(analysis, "sampled_space", "d4")
    y = _values(made)
    positive = made.params["awr_temperature"] > 0
    y = y[positive]
    x = {n: made.params[n][positive] for n in NAMES}
    assert row["r2_batch_size"] == pytest.approx(_ols_r2([_z(np.log(x["batch_size"]))], y))  # log axis: its log
    assert row["r2_expectile"] == pytest.approx(_ols_r2([_z(x["expectile"])], y))  # linear axis: as it is
    assert row["r2_alpha"] == pytest.approx(_ols_r2([_z(np.log(x["awr_temperature"]))], y))  # the paper's log α
    logged = [_z(np.log(x[n])) if n != "expectile" else _z(x[n]) for n in NAMES]
    assert row["r2_main"] == pytest.approx(_ols_r2(logged, y))
    assert {f"pd_range_{k}" for k in ("eta", "alpha", "batch_size", "expectile")} <= set(row)
    shown = _shown(analysis, "sampled_space", "d4")
    assert {"R²_η", "R²_α", "R²_batch_size", "R²_expectile", "R²_main", "R²_full", "PD range expectile"} <= set(shown)


def test_fanova_table_covers_every_axis_and_pair(stored):
    _, made, analysis = stored
    y = _values(made)
    frame = pd.DataFrame({n: made.params[n] for n in NAMES})
    optuna = fanova_importances(frame, y, seed=0, log_params=LOGGED, normalize=False)
    rows = [r for r in analysis.tables["fanova"].frame.to_dict("records") if r["landscape"] == "d4"]
    row = next(r for r in rows if r["phase"] == 2)
    for name in NAMES:
        assert row[f"importance_{name}"] == pytest.approx(optuna[name], rel=1e-9), name
    assert row["interaction"] == pytest.approx(max(0.0, 1 - sum(optuna.values())))
    pairs = [k for k in row if k.startswith("interaction_")]
    assert len(pairs) == 6 and "interaction_batch_size__expectile" in pairs
    assert row["pairwise"] == pytest.approx(sum(row[k] for k in pairs))
    assert math.isfinite(row["cosine_to_previous"])
    shown = next(r for r in analysis.tables["fanova"].display.to_dict("records") if r["Landscape"] == "d4")
    assert {"Importance batch_size", "Importance expectile", "Top pair", "Pairwise"} <= set(shown)
    plane = [r for r in analysis.tables["fanova"].display.to_dict("records") if r["Landscape"] == "plane"][0]
    assert plane["Pairwise"] == "–" and plane["Importance η"] != "–"  # the plane's row keeps its columns


def test_landscape_figure_draws_a_named_slice_or_the_two_most_important_axes(stored):
    url, made, analysis = stored
    land = next(x for x in analysis.landscapes if x.name == "d4")
    result = landscape_figure(land, grid=8, axes=("learning_rate", "expectile"))
    assert result.figure is not None
    assert "(η, expectile)" in result.caption and "α, batch_size held at each phase's best" in result.caption
    assert "other axes at the best configuration" in result.figure.get_suptitle()
    frame = pd.DataFrame({n: made.params[n] for n in NAMES})
    importance = fanova_importances(frame, _values(made), seed=0, log_params=LOGGED, normalize=False)
    top = sorted(sorted(importance, key=lambda n: -importance[n])[:2], key=NAMES.index)
    assert default_slice_axes(land, 2) == tuple(top)
    assert "most important by fANOVA" in landscape_figure(land, grid=8).caption
    with pytest.raises(GcrlHpoError, match="has no axis 'discount'"):
        landscape_figure(land, axes=("learning_rate", "discount"))


def test_export_and_the_dashboard_note_carry_the_extra_axes(stored):
    url, made, analysis = stored
    frame = results_frame(analysis.landscapes)
    assert list(frame.columns[len(RESULT_COLUMNS) : len(RESULT_COLUMNS) + 2]) == ["batch_size", "expectile"]
    d4 = frame[(frame["landscape"] == "d4") & (frame["phase"] == 1)]
    np.testing.assert_allclose(d4["expectile"], made.params["expectile"][d4["config_index"]])
    assert frame.loc[frame["landscape"] == "plane", "expectile"].isna().all()
    import optuna

    note = phase_note(optuna.load_study(study_name="d4/phase-1", storage=url), figures=[])
    assert "| config | η | α | batch_size | expectile | success |" in note
    line = next(line for line in note.splitlines() if line.startswith("| 0 |"))
    assert f"| {int(made.params['batch_size'][0])} | {made.params['expectile'][0]:.3g} |" in line


def test_report_axes_option_must_name_two_axes_a_landscape_has():
    analysis = SimpleNamespace(landscapes=[SimpleNamespace(axis_names=NAMES)])
    assert _slice_axes("learning_rate, expectile", analysis) == ("learning_rate", "expectile")
    assert _slice_axes(None, analysis) is None
    with pytest.raises(GcrlHpoError, match="two different axes"):
        _slice_axes("expectile", analysis)
    with pytest.raises(GcrlHpoError, match="no landscape analysed has both"):
        _slice_axes("learning_rate,discount", analysis)


# ---------------------------------------------------------------------------------------------------------------------
# Pinned axes (low == high): not axes of the analysis, named once in the captions

PIN3_AXES = {"awr_temperature": {"low": 10.0, "high": 10.0}, **AXES}  # α pinned; η, batch_size, expectile swept
PIN3 = ("learning_rate", "batch_size", "expectile")
PIN1_AXES = {  # α pinned at 0 (uniform weights): no log-α filter may drop the configurations
    "learning_rate": {"low": 3e-4, "high": 3e-4, "log": True},
    "awr_temperature": {"low": 0.0, "high": 0.0},
    "expectile": {"low": 0.5, "high": 0.99},
}


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    root = tmp_path_factory.mktemp("pinned")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    made = {
        "pin3": build_synthetic_landscape(url, "pin3", n_configs=16, n_phases=2, n_seeds=2, axes=PIN3_AXES),
        "pin1": build_synthetic_landscape(url, "pin1", n_configs=16, n_phases=2, n_seeds=2, axes=PIN1_AXES),
        "planepin": build_synthetic_landscape(
            url, "planepin", n_configs=16, n_phases=2, n_seeds=2, axes={"expectile": {"low": 0.7, "high": 0.7}}
        ),
    }
    analysis = analyze(open_storage(url), list(made), OPTIONS, tables=["1", "6", "10", "11"])
    return url, made, analysis


def _land(analysis, name):
    return next(land for land in analysis.landscapes if land.name == name)


def _filled(row: dict) -> set[str]:
    """The keys of a frame row that hold a value (a suite's frame has every landscape's columns, NaN elsewhere)."""
    return {key for key, value in row.items() if not (isinstance(value, float) and math.isnan(value))}


def _u(values: np.ndarray, log: bool) -> np.ndarray:
    v = np.log(values) if log else values
    return (v - v.min()) / (v.max() - v.min())


def test_pinned_axes_are_loaded_but_are_not_axes_of_the_analysis(pinned):
    url, made, analysis = pinned
    pin3, pin1, planepin = (_land(analysis, n) for n in ("pin3", "pin1", "planepin"))
    assert pin3.axis_names == PIN3 and [a.name for a in pin3.pinned_axes] == ["awr_temperature"]
    assert [a.name for a in pin3.space_axes] == ["learning_rate", "awr_temperature", "batch_size", "expectile"]
    assert pin1.axis_names == ("expectile",) and pin1.pinned_text == "η pinned at 0.0003, α pinned at 0"
    assert planepin.axis_names == ("learning_rate", "awr_temperature") and planepin.extra_axes == ()
    assert (pin3.plane, pin1.plane, planepin.plane) == (False, False, True)
    assert (pin3.results["awr_temperature"] == 10.0).all() and (planepin.results["expectile"] == 0.7).all()
    assert made["pin3"].units.shape == (16, 3) and len(pin3.record.phase(1).design[0]["unit"]) == 3
    with pytest.raises(GcrlHpoError, match=r"'awr_temperature' is pinned \(α pinned at 10\); its swept axes are"):
        pin3.axis("awr_temperature")


def test_tables_name_the_pinned_values_once_in_their_captions(pinned):
    _, made, analysis = pinned
    line = "pin3: α pinned at 10; pin1: η pinned at 0.0003, α pinned at 0; planepin: expectile pinned at 0.7."
    for key in ("final_landscape", "phase_mobility", "sampled_space", "fanova"):
        assert analysis.tables[key].caption.count("Pinned axes (") == 1, key
        assert line in analysis.tables[key].caption, key
    final = analysis.tables["final_landscape"]
    row, shown = _row(analysis, "final_landscape", "pin3"), _shown(analysis, "final_landscape", "pin3")
    assert row["best_awr_temperature"] == 10.0
    assert row["best_batch_size"] == made["pin3"].params["batch_size"][row["best_config"]]
    assert shown["Best config (η, batch_size, expectile)"].startswith(f"{row['best_config']} (")
    assert _shown(analysis, "final_landscape", "pin1")["Best config (expectile)"].startswith(
        f"{_row(analysis, 'final_landscape', 'pin1')['best_config']} ("
    )
    assert _row(analysis, "final_landscape", "planepin")["best_expectile"] == 0.7
    assert "Best config (η, α)" in _shown(analysis, "final_landscape", "planepin")
    assert "Best config (η, α, expectile)" not in final.display.columns


def test_mobility_drift_is_over_the_swept_axes(pinned):
    _, made, analysis = pinned
    for name, axes in (("pin3", PIN3), ("pin1", ("expectile",))):
        m = made[name]
        u = np.column_stack([_u(m.params[a], a in LOGGED) for a in axes])
        top_1, top_2 = top_set(m.success[0]), top_set(m.success[1])
        expected = np.linalg.norm(u[top_1].mean(axis=0) - u[top_2].mean(axis=0))
        assert _row(analysis, "phase_mobility", name)["drift_1_2"] == pytest.approx(expected), name
    m = made["planepin"]  # the paper's (log η, α) plane; the pinned expectile adds nothing
    u = unit_coordinates(m.params["learning_rate"], m.params["awr_temperature"])
    expected = np.linalg.norm(u[top_set(m.success[0])].mean(axis=0) - u[top_set(m.success[1])].mean(axis=0))
    assert _row(analysis, "phase_mobility", "planepin")["drift_1_2"] == pytest.approx(expected)


def test_sampled_space_fits_the_swept_axes_only(pinned):
    _, made, analysis = pinned
    m = made["pin3"]
    y = _values(m)
    x = {a: _z(np.log(m.params[a])) if a in LOGGED else _z(m.params[a]) for a in PIN3}
    row = _row(analysis, "sampled_space", "pin3")
    assert row["n_configs"] == 16  # no α = 0 filter: α is pinned, not a (log) predictor
    assert row["r2_main"] == pytest.approx(_ols_r2(list(x.values()), y))
    products = [x[a] * x[b] for a, b in combinations(PIN3, 2)]
    assert row["r2_full"] == pytest.approx(_ols_r2([*x.values(), *products], y))
    assert row["r2_batch_size"] == pytest.approx(_ols_r2([x["batch_size"]], y))
    assert not {"r2_alpha", "pd_range_alpha"} & _filled(row)  # the frame is shared: other rows' columns are NaN
    m1, row1 = made["pin1"], _row(analysis, "sampled_space", "pin1")
    y1 = _values(m1)
    r2 = _ols_r2([_z(m1.params["expectile"])], y1)
    assert (
        row1["n_configs"] == 16
        and row1["r2_expectile"] == pytest.approx(r2)
        and row1["r2_main"] == row1["r2_full"] == pytest.approx(r2)
    )
    assert {k for k in _filled(row1) if k.startswith(("r2_", "pd_range_")) and not k.endswith("_margin")} == {
        "r2_expectile",
        "r2_main",
        "r2_full",
        "pd_range_expectile",
    }
    mp, rowp = made["planepin"], _row(analysis, "sampled_space", "planepin")
    positive = mp.params["awr_temperature"] > 0
    paper = log_linear_r2(
        mp.params["learning_rate"][positive],
        mp.params["awr_temperature"][positive],
        _values(mp)[positive],
        n_boot=OPTIONS.r2_boot,
        seed=OPTIONS.seed,
    )
    assert rowp["r2_eta"] == pytest.approx(paper["eta"].r2) and rowp["r2_full"] == pytest.approx(paper["full"].r2)
    assert "r2_expectile" not in _filled(rowp)


def test_fanova_is_over_the_swept_axes_only(pinned):
    _, made, analysis = pinned
    rows = analysis.tables["fanova"].frame.to_dict("records")
    for name, axes, log in (("pin3", PIN3, LOGGED), ("pin1", ("expectile",), ()), ("planepin", NAMES[:2], LOGGED)):
        m = made[name]
        frame = pd.DataFrame({a: m.params[a] for a in axes})
        expected = fanova_importances(frame, _values(m), seed=0, log_params=log, normalize=False)
        row = next(r for r in rows if r["landscape"] == name and r["phase"] == 2)
        assert {k.removeprefix("importance_") for k in _filled(row) if k.startswith("importance_")} == set(axes), name
        for axis in axes:
            assert row[f"importance_{axis}"] == pytest.approx(expected[axis], rel=1e-9), (name, axis)
    pin3 = next(r for r in rows if r["landscape"] == "pin3" and r["phase"] == 2)
    assert sorted(k for k in _filled(pin3) if k.startswith("interaction_")) == [
        "interaction_batch_size__expectile",
        "interaction_learning_rate__batch_size",
        "interaction_learning_rate__expectile",
    ]


def test_the_figure_slices_swept_axes_and_draws_one_swept_axis_as_a_curve(pinned):
    from gcrl_hpo.analysis.gp_fits import fit_gp_curve

    _, made, analysis = pinned
    pin3, pin1, planepin = (_land(analysis, n) for n in ("pin3", "pin1", "planepin"))
    m = made["pin3"]
    frame = pd.DataFrame({a: m.params[a] for a in PIN3})
    importance = fanova_importances(frame, _values(m), seed=0, log_params=LOGGED, normalize=False)
    top = sorted(sorted(importance, key=lambda n: -importance[n])[:2], key=PIN3.index)
    assert default_slice_axes(pin3, 2) == tuple(top)
    result = landscape_figure(pin3, grid=8, axes=("learning_rate", "expectile"))
    assert "batch_size held at each phase's best" in result.caption and "α, batch_size held" not in result.caption
    assert (
        "of the 3-axis landscape" in result.caption and "Not axes of the landscape: α pinned at 10." in result.caption
    )
    with pytest.raises(GcrlHpoError, match="'awr_temperature' is pinned .* its swept axes are learning_rate, batch"):
        landscape_figure(pin3, axes=("awr_temperature", "expectile"))
    assert landscape_figure(planepin, grid=8).caption == "Axes (η, α); expectile pinned at 0.7."
    # One swept axis: per phase the GP mean ± std over it (fit_gp_curve), the configurations as dots.
    with pytest.raises(GcrlHpoError, match="a 2-D slice needs two swept axes"):
        default_slice_axes(pin1, 2)
    curve = landscape_figure(pin1, grid=12)
    assert curve.figure is not None and curve.caption.startswith("One swept axis, expectile")
    assert "η pinned at 0.0003, α pinned at 0" in curve.caption
    panels = [ax for ax in curve.figure.axes if ax.get_title().startswith("phase")]
    assert [ax.get_title() for ax in panels] == ["phase 1", "phase 2"]
    x = made["pin1"].params["expectile"]
    z = made["pin1"].r_dist[1].mean(axis=1)
    expected = fit_gp_curve(x, z, (x.min(), x.max()), grid=12)
    (line,) = panels[1].lines
    np.testing.assert_allclose(line.get_xdata(), np.linspace(x.min(), x.max(), 12))
    np.testing.assert_allclose(line.get_ydata(), expected.mean)
    dots = panels[1].collections[1].get_offsets()  # [0] is the ± std band
    np.testing.assert_allclose(np.sort(dots[:, 0]), np.sort(x))
    with pytest.raises(GcrlHpoError, match="'learning_rate' is pinned"):
        landscape_figure(pin1, axes=("learning_rate", "expectile"))


def test_the_gp_curve_follows_a_known_function_and_is_unsure_away_from_the_data():
    from gcrl_hpo.analysis.gp_fits import fit_gp_curve

    x = np.concatenate([np.linspace(0.0, 0.4, 12), np.linspace(0.8, 1.0, 6)])  # a gap in (0.4, 0.8)
    curve = fit_gp_curve(x, np.sin(3 * x), (0.0, 1.0), grid=11)
    np.testing.assert_allclose(curve.x, np.linspace(0, 1, 11))
    near = np.isin(np.round(curve.x, 6), [0.0, 0.1, 0.2, 0.3, 0.9, 1.0])
    np.testing.assert_allclose(curve.mean[near], np.sin(3 * curve.x[near]), atol=0.05)
    assert curve.std[np.argmin(np.abs(curve.x - 0.6))] > 2 * curve.std[near].max() and (curve.std >= 0).all()


def test_export_keeps_the_pinned_values_and_the_report_refuses_a_pinned_slice_axis(pinned, tmp_path):
    from gcrl_hpo.analysis.report import write_report

    _, made, analysis = pinned
    frame = results_frame(analysis.landscapes)
    assert (frame.loc[frame["landscape"] == "pin3", "awr_temperature"] == 10.0).all()
    assert (frame.loc[frame["landscape"] == "planepin", "expectile"] == 0.7).all()
    pin1 = _land(analysis, "pin1")
    with pytest.raises(GcrlHpoError, match="no landscape analysed has both; their axes are expectile"):
        _slice_axes("learning_rate,expectile", SimpleNamespace(landscapes=[pin1]))
    only = dataclasses.replace(analysis, landscapes=[_land(analysis, "pin3")])
    report = write_report(only, tmp_path / "report", formats=("png",), landscape_axes=("awr_temperature", "expectile"))
    assert any(
        "has no swept axis awr_temperature (pinned) (its swept axes: learning_rate, batch_size, expectile)" in line
        for line in report.missing
    ), report.missing
    assert "Not axes of the landscape: α pinned at 10." in (tmp_path / "report" / "index.md").read_text()


def test_table_3_says_a_swept_batch_size_gives_each_configuration_its_own_ess_batch(tmp_path):
    """With B on an axis, the agent config's one batch_size is not what the training-time ESS was computed on: the row
    carries no single B and the note says each configuration's own (capped at 256); a probe ESS keeps its B."""
    url = f"sqlite:///{tmp_path / 'b.db'}"
    success = np.random.default_rng(0).uniform(0, 1, size=(2, 16, 2))
    trained = {"ess": np.full_like(success, 0.5), "train_ess_256": np.full_like(success, 0.25)}
    build_synthetic_landscape(url, "swept", n_configs=16, n_phases=2, n_seeds=2, axes=AXES, diagnostics=trained)
    build_synthetic_landscape(url, "fixed", n_configs=16, n_phases=2, n_seeds=2, diagnostics=trained)
    analysis = analyze(open_storage(url), ["swept", "fixed"], OPTIONS, tables=["3"])
    table = analysis.tables["phase_ess"]
    rows = {row["landscape"]: row for row in table.frame.to_dict("records") if row["phase"] == 2}
    assert rows["swept"]["source"] == rows["fixed"]["source"] == "training-256"
    assert rows["swept"]["ess_mean"] == pytest.approx(0.25)
    assert math.isnan(rows["swept"]["batch"]) and rows["fixed"]["batch"] == 256  # None in the frame: NaN
    inputs = {line.split(" ", 1)[0]: line for line in table.inputs}
    assert "each configuration's own last training minibatch" in inputs["swept"] and "256" in inputs["swept"]
    assert "B = 256" in inputs["fixed"]
