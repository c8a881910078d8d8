"""Landscapes in d dimensions: the generalised metrics against hand transcriptions of the paper's formulas, and the
tables, figures, export and dashboard note of a stored 4-axis synthetic landscape (η, α, batch_size, expectile)."""

from __future__ import annotations

import math
from itertools import combinations
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from gcrl_hpo.analysis.export import RESULT_COLUMNS, results_frame
from gcrl_hpo.analysis.figures import default_slice_axes, fit_gp_slice, landscape_figure
from gcrl_hpo.analysis.loading import load_landscape
from gcrl_hpo.analysis.publish import phase_note
from gcrl_hpo.analysis.robustness import (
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
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
from gcrl_hpo.cli.analysis import _slice_axes
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.rdb import open_storage

AXES = {"expectile": {"low": 0.5, "high": 0.99}, "batch_size": {"low": 64, "high": 1024, "log": True, "type": "int"}}
NAMES = ("learning_rate", "awr_temperature", "batch_size", "expectile")  # canonical order: batch_size first
LOGGED = ("learning_rate", "batch_size")
OPTIONS = AnalysisOptions(r2_boot=50, n_trees=30, pd_grid=6)


# ---------------------------------------------------------------------------------------------------------------------
# Pure functions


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
    means = made.success[1].mean(axis=1)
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
    y = made.success[1].mean(axis=1)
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
    y = made.success[1].mean(axis=1)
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
    importance = fanova_importances(frame, made.success[1].mean(axis=1), seed=0, log_params=LOGGED, normalize=False)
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
