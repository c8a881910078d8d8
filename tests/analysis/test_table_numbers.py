"""Every table's cells, and the landscape figure's region levels, against a short independent transcription of the
paper's formula computed here from the arrays the test stored.

The stored suite is two landscapes on one dataset (GCIVL and QRL, 16 configurations × 3 phases × 3 seeds, raw arrays
of 40 transitions per seed) whose values differ in every seed, configuration and phase, and whose R_dist is drawn
independently of the success: a table fed one seed's values, another phase, R_dist for success, a normalised fANOVA
or a partial dependence taken at one α instead of averaged over the design gives other numbers and fails here.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import pytest
from scipy import stats

from gcrl_hpo.analysis.landscape_figures import REGION_LEVELS, landscape_figure
from gcrl_hpo.analysis.loading import load_landscape
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
from gcrl_hpo.landscape.design import sobol_unit_points
from gcrl_hpo.metrics.robustness import fanova_importances
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import VALUE_DIGITS

P, N, K, n = 3, 16, 3, 40
T = P - 1  # the final phase, 0-based
NAMES = ("pin-a", "pin-b")
OPTIONS = AnalysisOptions(subsample_sizes=(8, 12), subsample_boot=200, r2_boot=50, n_trees=20, pd_grid=8)
DIAGNOSTICS = ("fr_auc", "gap", "mrr", "ess", "top5", "saturation", "train_ess", "train_ess_256")


def _arrays(rng: np.random.Generator) -> dict[str, np.ndarray]:
    success = rng.integers(0, 101, size=(P, N, K)) / 100.0  # fewer ties than tenths
    # R_dist: a bump in the design's unit square whose centre moves with the phase (so that the figure's GP surface
    # has a peak to outline), plus seed noise; drawn independently of the success.
    units = sobol_unit_points(N, 0)
    centres = rng.uniform(0.25, 0.75, size=(P, 1, 2))
    bump = np.exp(-np.sum((units[None] - centres) ** 2, axis=-1) / 0.08)  # [P, N]
    r_dist = np.clip(0.1 + 0.8 * bump[..., None] + rng.normal(0.0, 0.03, size=(P, N, K)), 0.0, 1.0)
    out = {
        "success": success,
        "r_dist": r_dist,
        "adv": 0.15 * rng.normal(size=(P, N, K, n)),
        "oracle": rng.normal(size=n),
    }
    for name in DIAGNOSTICS:
        out[name] = rng.uniform(0.05, 0.95, size=(P, N, K))
    return out


def _means(success: np.ndarray) -> np.ndarray:
    """Trial values as stored: seed-mean success rounded to the fraction it is (schema.trial_value)."""
    return np.round(success.mean(axis=-1), VALUE_DIGITS)


def _best(success: np.ndarray, r_dist: np.ndarray) -> int:
    """Highest seed-mean success; ties by mean R_dist, then the lower index (the paper's selection rule)."""
    means, r = _means(success), _means(r_dist)
    return min(range(len(means)), key=lambda i: (-means[i], -r[i], i))


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    root = tmp_path_factory.mktemp("pinned")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    store = open_artifact_store(str(root / "artifacts"))
    rng = np.random.default_rng(20250615)
    data = {}
    for name, agent in zip(NAMES, ("gcivl", "qrl"), strict=True):
        arrays = _arrays(rng)
        if name == "pin-b":  # close to pin-a at T, so the pair is close in table 7
            arrays["success"][T] = np.clip(data["pin-a"]["success"][T] + rng.choice([-0.05, 0.0, 0.05], (N, K)), 0, 1)
        stored = build_synthetic_landscape(
            url,
            name,
            agent=agent,
            n_configs=N,
            n_phases=P,
            n_seeds=K,
            success=arrays["success"],
            r_dist=arrays["r_dist"],
            diagnostics={key: arrays[key] for key in DIAGNOSTICS},
            artifact_store=store,
            adv_matched=arrays["adv"],
            oracle_adv=arrays["oracle"],
        )
        arrays["eta"], arrays["alpha"] = stored.learning_rate, stored.awr_temperature
        data[name] = arrays
    for arrays in data.values():  # the fixture's values must not hide a wrong input behind a tie
        for t in range(P):
            means = np.sort(_means(arrays["success"][t]))[::-1]
            assert means[0] > means[1] and means[1] > means[2], "unique best and unique top-2 set"
        assert np.all(arrays["alpha"] > 0)
    analysis = analyze(open_storage(url), list(NAMES), OPTIONS, artifact_store=store)
    return url, data, analysis


def _row(analysis, key: str, landscape: str, **match) -> dict:
    rows = [r for r in analysis.tables[key].frame.to_dict("records") if r.get("landscape") == landscape]
    rows = [r for r in rows if all(r[k] == v for k, v in match.items())]
    assert len(rows) == 1, (key, landscape, match, rows)
    return rows[0]


def test_table_1_final_landscape(suite):
    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        means = _means(d["success"][T])
        row = _row(analysis, "final_landscape", name)
        assert row["phase"] == P
        assert row["max_success"] == pytest.approx(means.max())
        assert row["mean_success"] == pytest.approx(means.mean())
        assert row["rho_0.9"] == pytest.approx(np.mean(means >= 0.9 * means.max()))
        assert row["rho_0.8"] == pytest.approx(np.mean(means >= 0.8 * means.max()))
        assert row["best_config"] == _best(d["success"][T], d["r_dist"][T])


def test_table_2_compact_diagnostics(suite):
    _, data, analysis = suite
    table = analysis.tables["compact_diagnostics"]
    for name in NAMES:
        d = data[name]
        best = _best(d["success"][T], d["r_dist"][T])
        row = _row(analysis, "compact_diagnostics", name)
        assert row["best_config"] == best
        for key in ("fr_auc", "gap", "mrr", "ess", "top5", "saturation"):
            assert row[key] == pytest.approx(d[key][T, best].mean()), key
        assert row["max_success"] == pytest.approx(_means(d["success"][T]).max())
        assert (row["negatives"], row["num_negatives"]) == ("cross", 255)
    assert "cross-goal negatives (K = 255: the other anchors' matched goals" in table.caption


def test_table_3_phase_ess_on_256_training_samples(suite):
    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        for t in range(P):
            ess, r = d["train_ess_256"][t], d["r_dist"][t]
            normalised = r / r.max(axis=0, keepdims=True)  # R̃_t(λ, k) = R_t(λ, k) / max_λ' R_t(λ', k)
            pearson = stats.pearsonr(ess.ravel(), normalised.ravel())
            row = _row(analysis, "phase_ess", name, phase=t + 1)
            assert row["source"] == "training-256" and row["batch"] == 256
            assert row["ess_mean"] == pytest.approx(ess.mean())
            assert row["ess_std"] == pytest.approx(ess.std(ddof=0))
            assert (row["r"], row["p"]) == (pytest.approx(pearson.statistic), pytest.approx(pearson.pvalue))
            assert row["n"] == N * K


def test_table_4_advantage_rank(suite):
    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        adv = d["adv"][T, _best(d["success"][T], d["r_dist"][T])]  # [K, n]
        seed_r = np.mean([stats.spearmanr(adv[a], adv[b]).statistic for a, b in combinations(range(K), 2)])
        oracle_r = np.mean([stats.spearmanr(adv[k], d["oracle"]).statistic for k in range(K)])
        row = _row(analysis, "advantage_rank", name)
        assert row["seed_spearman"] == pytest.approx(seed_r, abs=1e-6)
        assert row["oracle_spearman"] == pytest.approx(oracle_r, abs=1e-6)
        assert row["n_transitions"] == n


def test_table_5_seed_variance(suite):
    _, data, analysis = suite
    nu = {}
    for name in NAMES:
        variance = data[name]["success"][T].var(axis=1, ddof=1)  # σ²(λ), unbiased
        nu[name] = variance.mean()
        row = _row(analysis, "seed_variance", name)
        assert row["mean_seed_variance"] == pytest.approx(nu[name])
        assert row["max_seed_variance"] == pytest.approx(variance.max())
    (summary,) = analysis.tables["seed_variance"].summary.to_dict("records")
    assert summary["min_mean_seed_variance"] == pytest.approx(min(nu.values()))
    assert summary["max_mean_seed_variance"] == pytest.approx(max(nu.values()))
    assert summary["mean_mean_seed_variance"] == pytest.approx(np.mean(list(nu.values())))


def test_table_6_phase_mobility(suite):
    _, data, analysis = suite
    q = math.ceil(0.10 * N)
    for name in NAMES:
        d = data[name]
        log_eta, alpha = np.log(d["eta"]), d["alpha"]
        u = np.column_stack([(log_eta - log_eta.min()) / np.ptp(log_eta), (alpha - alpha.min()) / np.ptp(alpha)])
        tops = [set(np.argsort(-_means(d["success"][t]))[:q]) for t in range(P)]
        row = _row(analysis, "phase_mobility", name)
        assert row["top_q"] == q
        js, ds = [], []
        for t in range(P - 1):
            a, b = tops[t], tops[t + 1]
            j = len(a & b) / len(a | b)
            drift = np.linalg.norm(u[sorted(a)].mean(axis=0) - u[sorted(b)].mean(axis=0))
            assert row[f"jaccard_{t + 1}_{t + 2}"] == pytest.approx(j)
            assert row[f"drift_{t + 1}_{t + 2}"] == pytest.approx(drift)
            js.append(j)
            ds.append(drift)
        assert (row["mean_jaccard"], row["mean_drift"]) == (pytest.approx(np.mean(js)), pytest.approx(np.mean(ds)))


def test_table_7_subsampling(suite):
    _, data, analysis = suite
    mu = {name: _means(data[name]["success"][T]) for name in NAMES}
    better, worse = sorted(NAMES, key=lambda name: -mu[name].mean())
    frame = analysis.tables["subsampling"].frame
    assert len(frame) == 1, "the two landscapes are a close pair"
    row = frame.iloc[0]
    labels = {"pin-a": "GCIVL", "pin-b": "QRL"}
    assert (row["better"], row["worse"]) == (labels[better], labels[worse])
    assert row["full_gap"] == pytest.approx(mu[better].mean() - mu[worse].mean())
    for q in OPTIONS.subsample_sizes:
        rng = np.random.default_rng(42)  # the paper's seed, one stream per q
        wins = []
        for _ in range(OPTIONS.subsample_boot):
            index = rng.choice(N, size=q, replace=False)
            wins.append(mu[better][index].mean() > mu[worse][index].mean())
        assert row[f"agreement_q{q}"] == pytest.approx(100.0 * np.mean(wins))


def _weights(adv: np.ndarray, alpha: float, w_max: float) -> np.ndarray:
    return np.minimum(np.exp(alpha * adv), w_max)


def _ess(w: np.ndarray) -> float:
    return float(w.sum() ** 2 / (w.size * np.sum(w**2)))


def test_table_8_wmax(suite):
    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        row = _row(analysis, "wmax", name)
        for w_max in OPTIONS.w_max_grid:
            ess, top5, sat = [], [], []
            for config in range(N):
                adv = d["adv"][T, config].reshape(-1)  # A⁺(λ): every seed's diagonal, concatenated
                w = _weights(adv, d["alpha"][config], w_max)
                top = np.sort(w)[::-1][: math.ceil(0.05 * w.size)]
                ess.append(_ess(w))
                top5.append(top.sum() / w.sum())
                sat.append(np.sum(w * (np.exp(d["alpha"][config] * adv) >= w_max)) / w.sum())
            assert row[f"ess_w{w_max:g}"] == pytest.approx(np.mean(ess))
            assert row[f"top5_w{w_max:g}"] == pytest.approx(np.mean(top5))
            assert row[f"saturation_w{w_max:g}"] == pytest.approx(np.mean(sat))


def test_table_9_normalization(suite):
    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        row = _row(analysis, "normalization", name)
        expected = {"raw": [], "zscore": [], "clipped_std": [], "rank": []}
        for config in range(N):
            a = d["adv"][T, config].reshape(-1)
            mu, sigma = a.mean(), a.std()
            clipped = np.clip(a, mu - 3 * sigma, mu + 3 * sigma)
            expected["raw"].append(_ess(_weights(a, d["alpha"][config], 100.0)))
            expected["zscore"].append(_ess(_weights((a - mu) / sigma, 1.0, 100.0)))
            expected["clipped_std"].append(_ess(_weights((clipped - clipped.mean()) / clipped.std(), 1.0, 100.0)))
            expected["rank"].append(_ess(_weights((stats.rankdata(a) - 1) / (a.size - 1), 1.0, 100.0)))
        for method, values in expected.items():
            assert row[f"ess_{method}"] == pytest.approx(np.mean(values)), method


def _r2(columns: list[np.ndarray], y: np.ndarray) -> float:
    design = np.column_stack([np.ones_like(y), *columns])
    beta, *_ = np.linalg.lstsq(design, y, rcond=None)
    return 1.0 - np.sum((y - design @ beta) ** 2) / np.sum((y - y.mean()) ** 2)


def test_table_10_sampled_space(suite):
    from sklearn.ensemble import RandomForestRegressor

    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        y = _means(d["success"][T])
        log_eta, log_alpha = np.log(d["eta"]), np.log(d["alpha"])
        ell, a = stats.zscore(log_eta), stats.zscore(log_alpha)
        row = _row(analysis, "sampled_space", name)
        assert row["r2_eta"] == pytest.approx(_r2([ell], y))
        assert row["r2_alpha"] == pytest.approx(_r2([a], y))
        assert row["r2_main"] == pytest.approx(_r2([ell, a], y))
        assert row["r2_full"] == pytest.approx(_r2([ell, a, ell * a], y))
        x = np.column_stack([log_eta, log_alpha])
        forest = RandomForestRegressor(
            n_estimators=OPTIONS.n_trees, max_features="sqrt", bootstrap=True, random_state=OPTIONS.seed
        ).fit(x, y)
        for column, key in ((0, "pd_range_eta"), (1, "pd_range_alpha")):
            grid = np.linspace(x[:, column].min(), x[:, column].max(), OPTIONS.pd_grid)
            pd_curve = []
            for v in grid:  # PD(v) = |C|⁻¹ Σ_λ f(v, other coordinate of λ): averaged over the design
                probe = x.copy()
                probe[:, column] = v
                pd_curve.append(forest.predict(probe).mean())
            assert row[key] == pytest.approx(np.ptp(pd_curve)), key


def test_table_11_fanova(suite):
    import pandas as pd

    _, data, analysis = suite
    for name in NAMES:
        d = data[name]
        params = pd.DataFrame({"learning_rate": d["eta"], "awr_temperature": d["alpha"]})
        previous = None
        for t in range(P):
            raw = fanova_importances(params, _means(d["success"][t]), seed=OPTIONS.seed, normalize=False)
            interaction = max(0.0, 1.0 - sum(raw.values()))
            vector = np.array([raw["learning_rate"], raw["awr_temperature"], interaction])
            row = _row(analysis, "fanova", name, phase=t + 1)
            assert row["importance_learning_rate"] == pytest.approx(raw["learning_rate"])
            assert row["importance_awr_temperature"] == pytest.approx(raw["awr_temperature"])
            assert row["interaction"] == pytest.approx(interaction)
            if previous is None:
                assert math.isnan(row["cosine_to_previous"])
            else:
                cosine = 1.0 - vector @ previous / (np.linalg.norm(vector) * np.linalg.norm(previous))
                assert row["cosine_to_previous"] == pytest.approx(cosine)
            previous = vector
        assert sum(raw.values()) < 0.999, "unnormalised: the main effects leave room for an interaction"


def test_landscape_figure_outlines_the_regions_at_fractions_of_the_best_observed_return(suite):
    from matplotlib.contour import ContourSet

    url, data, _ = suite
    land = load_landscape(open_storage(url), "pin-a")
    result = landscape_figure(land, grid=24)
    panels = [ax for ax in result.figure.axes if ax.get_title().startswith("phase")]
    assert len(panels) == P
    fractions = [level for level, *_ in REGION_LEVELS]
    assert fractions == [0.8, 0.9, 0.95]
    for t, ax in enumerate(panels):
        best = _means(data["pin-a"]["r_dist"][t]).max()  # the best observed R_dist of this phase
        drawn = [float(c.levels[0]) for c in ax.collections if isinstance(c, ContourSet) and len(c.levels) == 1]
        assert drawn, f"phase {t + 1}: no region outlined"
        expected = [f * best for f in fractions]
        for level in drawn:
            assert any(level == pytest.approx(e) for e in expected), (t, level, expected)
        assert drawn[0] == pytest.approx(0.8 * best)
