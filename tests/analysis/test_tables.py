"""The paper's tables from a stored landscape: hand-computed values on a tiny synthetic landscape (4 configurations ×
2 phases × 2 seeds), incomplete landscapes, suites, raw arrays, and ``gcrl-hpo analyze`` as a user runs it."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import TABLE_KEYS, AnalysisOptions, analyze, resolve_table_keys
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.robustness import phase_resolved_correlation, subsampling_stability
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.raw_arrays import RawArrays, RawArraysError, decode_raw_arrays, encode_raw_arrays
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import LandscapeNotFoundError, trial_value

# success[phase, config, seed]; seed means: phase 1 (0.7, 0.3, 0.6, 0.1), phase 2 (0.4, 0.8, 0.7, 0.4).
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
    ]
)
ESS = np.array(
    [
        [[0.5, 0.4], [0.3, 0.2], [0.6, 0.7], [0.1, 0.2]],
        [[0.2, 0.3], [0.4, 0.6], [0.5, 0.5], [0.9, 0.7]],
    ]
)
FAST = {"r2_boot": 100, "n_trees": 20, "pd_grid": 8}


def _diagnostics() -> dict[str, np.ndarray]:
    out = {name: np.full_like(SUCCESS, 0.5) for name in ("fr_auc", "gap", "mrr", "top5", "saturation")}
    out["fr_auc"] = 0.5 + 0.1 * SUCCESS
    out["ess"] = ESS
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny landscape (complete, with diagnostics), its partial twin, and one without diagnostics."""
    root = tmp_path_factory.mktemp("tables")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    full = build_synthetic_landscape(
        url, "tiny", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=_diagnostics()
    )
    build_synthetic_landscape(
        url, "partial", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=False, completed=[4, 2]
    )
    build_synthetic_landscape(
        url, "unstarted", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=False, completed=[4]
    )
    return url, full


def _rows(analysis, key):
    return analysis.tables[key].frame.to_dict("records")


def test_final_landscape_matches_the_hand_computed_breadth(tiny):
    url, _ = tiny
    analysis = analyze(open_storage(url), ["tiny"], tables=["final_landscape"])
    (row,) = _rows(analysis, "final_landscape")
    assert row["phase"] == 2 and row["n_configs"] == 4
    assert row["max_success"] == pytest.approx(0.8)
    assert row["mean_success"] == pytest.approx(0.575)
    assert row["rho_0.9"] == pytest.approx(0.25)  # 0.9 · 0.8 = 0.72: only 0.8
    assert row["rho_0.8"] == pytest.approx(0.5)  # 0.64: 0.8 and 0.7
    assert row["best_config"] == 1
    assert analysis.tables["final_landscape"].missing == [] and analysis.missing == []
    first = analyze(open_storage(url), ["tiny"], AnalysisOptions(phase=1), tables=["1"])
    (row,) = _rows(first, "final_landscape")
    assert (row["max_success"], row["mean_success"]) == (pytest.approx(0.7), pytest.approx(0.425))
    assert (row["rho_0.9"], row["rho_0.8"], row["best_config"]) == (pytest.approx(0.25), pytest.approx(0.5), 0)


def test_seed_variance_mobility_and_diagnostics_by_hand(tiny):
    url, full = tiny
    keys = ["seed_variance", "phase_mobility", "compact_diagnostics", "phase_ess"]
    analysis = analyze(open_storage(url), ["tiny"], tables=keys)
    (variance,) = _rows(analysis, "seed_variance")
    assert variance["mean_seed_variance"] == pytest.approx((0.0 + 0.02 + 0.02 + 0.02) / 4)
    summary = analysis.tables["seed_variance"].summary.to_dict("records")
    assert summary[0]["min_mean_seed_variance"] == pytest.approx(0.015)

    (mobility,) = _rows(analysis, "phase_mobility")
    # q = ⌈0.1 · 4⌉ = 1: T_1 = {0}, T_2 = {1}, disjoint; drift = distance of the two points in min–max (log η, α).
    assert mobility["top_q"] == 1 and mobility["jaccard_1_2"] == 0.0
    log_eta, alpha = np.log(full.learning_rate), full.awr_temperature
    u = np.column_stack([(log_eta - log_eta.min()) / np.ptp(log_eta), (alpha - alpha.min()) / np.ptp(alpha)])
    assert mobility["drift_1_2"] == pytest.approx(float(np.linalg.norm(u[0] - u[1])))
    assert mobility["mean_drift"] == pytest.approx(mobility["drift_1_2"])

    (diag,) = _rows(analysis, "compact_diagnostics")
    assert diag["best_config"] == 1 and diag["max_success"] == pytest.approx(0.8)
    assert diag["ess"] == pytest.approx(0.5)  # seeds (0.4, 0.6) of config 1 in phase 2
    assert diag["fr_auc"] == pytest.approx(0.58)

    ess_rows = {row["phase"]: row for row in _rows(analysis, "phase_ess")}
    expected = phase_resolved_correlation(ESS[1], full.r_dist[1])
    assert ess_rows[2]["ess_mean"] == pytest.approx(0.5125)
    assert (ess_rows[2]["r"], ess_rows[2]["p"]) == (pytest.approx(expected.r), pytest.approx(expected.p))
    assert ess_rows[2]["n"] == 8 and set(ess_rows) == {1, 2}


def test_a_seed_without_diagnostics_leaves_only_its_cell_out(tmp_path):
    url = f"sqlite:///{tmp_path / 'nan.db'}"
    diagnostics = _diagnostics()
    diagnostics["ess"] = ESS.copy()
    diagnostics["ess"][1, 1, 0] = np.nan  # config 1, seed 0 of phase 2 diverged: stored as null
    build_synthetic_landscape(url, "nan", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=diagnostics)
    analysis = analyze(open_storage(url), ["nan"], tables=["2", "3"])
    (diag,) = _rows(analysis, "compact_diagnostics")
    assert diag["best_config"] == 1 and diag["ess"] == pytest.approx(0.6)  # the evaluated seed only
    phase2 = [row for row in _rows(analysis, "phase_ess") if row["phase"] == 2][0]
    assert phase2["n"] == 7 and phase2["ess_mean"] == pytest.approx((0.5125 * 8 - 0.4) / 7)
    assert any("1 (configuration, seed) cells" in note for note in analysis.tables["phase_ess"].notes)


def test_phase_ess_prefers_the_256_sample_training_ess_and_says_when_it_falls_back(tmp_path):
    url = f"sqlite:///{tmp_path / 'train.db'}"
    diagnostics = _diagnostics()
    diagnostics["train_ess"] = 1.0 - ESS  # differs from the probe's ESS everywhere
    full_only = {**diagnostics}
    diagnostics["train_ess_256"] = 0.5 * ESS  # and from the full-batch ESS
    build_synthetic_landscape(
        url, "trained", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=diagnostics
    )
    build_synthetic_landscape(url, "full", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=full_only)
    build_synthetic_landscape(
        url, "older", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=_diagnostics()
    )
    analysis = analyze(open_storage(url), ["trained", "full", "older"], tables=["3"])
    rows = {(row["landscape"], row["phase"]): row for row in _rows(analysis, "phase_ess")}
    trained, full, older = rows[("trained", 2)], rows[("full", 2)], rows[("older", 2)]
    assert (trained["source"], full["source"], older["source"]) == ("training-256", "training-full", "probe")
    assert trained["ess_mean"] == pytest.approx(0.5 * 0.5125) and full["ess_mean"] == pytest.approx(1.0 - 0.5125)
    assert older["ess_mean"] == pytest.approx(0.5125)
    # r is a correlation: ESS → 1 − ESS flips its sign, ESS → ESS / 2 keeps it
    assert full["r"] == pytest.approx(-older["r"]) and trained["r"] == pytest.approx(older["r"])
    table = analysis.tables["phase_ess"]
    assert any("B = 256" in line for line in table.caption.split(";"))
    inputs = {line.split(" ", 1)[0]: line for line in table.inputs}
    assert "B = 256, a fixed subset of the first 256 samples" in inputs["trained"]
    assert "full last training minibatch" in inputs["full"] and "read as stored" in inputs["full"]
    assert "validation probe" in inputs["older"]
    display = table.display.set_index("Landscape")
    assert display.loc["older", "P2 ESS"].endswith("†") and display.loc["full", "P2 ESS"].endswith("‡")
    assert display.loc["trained", "P2 ESS"][-1].isdigit()


def test_an_incomplete_landscape_is_analysed_as_far_as_it_goes(tiny):
    url, _ = tiny
    analysis = analyze(open_storage(url), ["partial"], tables=["1", "6", "2", "3"])
    (row,) = _rows(analysis, "final_landscape")
    assert row["phase"] == 1 and row["max_success"] == pytest.approx(0.7)  # phase 2 has 2/4: T falls back to 1
    assert any("using phase 1 as T" in note for note in analysis.notes)
    assert any("phase 2: 2/4 configurations (incomplete)" in line for line in analysis.missing)
    assert analysis.tables["phase_mobility"].empty
    assert any("1→2" in line for line in analysis.tables["phase_mobility"].missing)
    assert any("diagnostics" in line for line in analysis.tables["compact_diagnostics"].missing)
    assert any("'ess'" in line for line in analysis.tables["phase_ess"].missing)

    asked = analyze(open_storage(url), ["partial"], AnalysisOptions(phase=2), tables=["1"])
    (row,) = _rows(asked, "final_landscape")
    assert (row["phase"], row["n_configs"]) == (2, 2)
    assert (row["max_success"], row["mean_success"]) == (pytest.approx(0.8), pytest.approx(0.6))
    assert any("analysed as far as it goes" in note for note in asked.notes)

    unstarted = analyze(open_storage(url), ["unstarted"], tables=["1"])
    assert unstarted.targets["unstarted"] == 1
    assert "unstarted: phase 2: not started" in unstarted.missing
    missing_phase = analyze(open_storage(url), ["unstarted"], AnalysisOptions(phase=2), tables=["1"])
    assert missing_phase.tables["final_landscape"].empty
    assert missing_phase.tables["final_landscape"].missing == ["unstarted: no phase with results to analyse"]


def test_a_suite_has_one_row_per_agent_and_environment(tmp_path):
    url = f"sqlite:///{tmp_path / 'suite.db'}"
    for name, agent in (("s-qrl", "qrl"), ("s-crl", "crl")):
        build_synthetic_landscape(url, name, agent=agent, n_configs=8, n_phases=2, n_seeds=3, diagnostics=False)
    build_synthetic_landscape(
        url, "s-cube", agent="gciql", dataset="cube-single-play-v0", n_configs=8, n_phases=2, n_seeds=3
    )
    options = AnalysisOptions(subsample_sizes=(4, 6), subsample_boot=200, **FAST)
    analysis = analyze(open_storage(url), ["s-qrl", "s-crl", "s-cube", "s-qrl"], options, tables=["1", "5", "7"])
    rows = _rows(analysis, "final_landscape")
    assert [(r["environment"], r["algorithm"]) for r in rows] == [
        ("antmaze-medium-navigate-v0", "CRL"),
        ("antmaze-medium-navigate-v0", "QRL"),
        ("cube-single-play-v0", "GCIQL"),
    ]
    summary = analysis.tables["seed_variance"].summary.set_index("environment")
    nu = {r["algorithm"]: r["mean_seed_variance"] for r in _rows(analysis, "seed_variance")}
    assert summary.loc["antmaze-medium-navigate-v0", "max_mean_seed_variance"] == pytest.approx(
        max(nu["CRL"], nu["QRL"])
    )
    assert summary.loc["cube-single-play-v0", "n_algorithms"] == 1
    table = analysis.tables["subsampling"]
    assert any("cube-single-play-v0" in line and "≥ 2 algorithms" in line for line in table.missing)
    means = {
        label: np.array([trial_value(s) for s in frame["success"]])
        for label, frame in (
            ("QRL", analysis.landscapes[0].phase_results(2)),
            ("CRL", analysis.landscapes[1].phase_results(2)),
        )
    }
    expected = subsampling_stability(means, sizes=(4, 6), n_boot=200, seed=42)
    assert len(table.frame) == expected[["better", "worse"]].drop_duplicates().shape[0]
    for _, row in table.frame.iterrows():
        got = expected[(expected.better == row.better) & (expected.q == 4)]["agreement"].iloc[0]
        assert row["agreement_q4"] == pytest.approx(got)
    if table.frame.empty:
        assert any("100 %" in note for note in table.notes)


def test_raw_array_tables_read_the_trial_artifacts(tmp_path):
    url = f"sqlite:///{tmp_path / 'raw.db'}"
    store = open_artifact_store(str(tmp_path / "artifacts"))
    build_synthetic_landscape(url, "raw", n_configs=4, n_phases=2, n_seeds=3, artifact_store=store, raw_batch=64)
    keys = ["advantage_rank", "wmax", "normalization"]
    analysis = analyze(open_storage(url), ["raw"], artifact_store=store, tables=keys)
    for key in keys:
        assert not analysis.tables[key].empty and analysis.tables[key].missing == [], key
    (rank,) = _rows(analysis, "advantage_rank")
    assert -1.0 <= rank["seed_spearman"] <= 1.0 and -1.0 <= rank["oracle_spearman"] <= 1.0
    assert rank["n_transitions"] == 64
    (wmax,) = _rows(analysis, "wmax")
    assert wmax["top5_w20"] <= wmax["top5_w200"] + 1e-12
    (norm,) = _rows(analysis, "normalization")
    assert norm["ess_rank"] == pytest.approx(0.92, abs=0.02)
    build_synthetic_landscape(
        url, "old", n_configs=4, n_phases=2, n_seeds=3, artifact_store=store, raw_batch=64, reference_artifact=False
    )
    found = analyze(open_storage(url), ["old"], artifact_store=store, tables=["advantage_rank"])
    assert not found.tables["advantage_rank"].empty  # found by its file name alone
    without = analyze(open_storage(url), ["raw"], tables=keys)
    for key in keys:
        assert without.tables[key].empty
        assert any("--artifacts" in line for line in without.tables[key].missing)


def test_raw_arrays_round_trip_and_drop_unevaluated_seeds():
    adv = np.array([[0.1, 0.2, 0.3], [np.nan, np.nan, np.nan], [0.3, 0.1, 0.2]])
    raw = decode_raw_arrays(encode_raw_arrays(RawArrays((0, 1, 2), adv, np.array([1.0, 2.0, 3.0]))))
    assert raw.seeds == (0, 2) and raw.adv_matched.shape == (2, 3)
    np.testing.assert_allclose(raw.oracle_adv, [1.0, 2.0, 3.0])
    with pytest.raises(RawArraysError):
        decode_raw_arrays(b"not an npz")


def test_table_selection_and_unknown_landscapes(tiny):
    url, _ = tiny
    assert resolve_table_keys(None) == list(TABLE_KEYS)
    assert resolve_table_keys(["11", "final_landscape", "1"]) == ["final_landscape", "fanova"]
    with pytest.raises(GcrlHpoError, match="unknown table"):
        resolve_table_keys(["12"])
    with pytest.raises(LandscapeNotFoundError, match="tiny"):
        analyze(open_storage(url), ["nope"])
    with pytest.raises(GcrlHpoError, match=r"--phase 9: landscape 'tiny' has phases 1–2\. Fix"):
        analyze(open_storage(url), ["tiny"], AnalysisOptions(phase=9))


def test_every_table_builds_on_the_tiny_landscape(tiny):
    url, _ = tiny
    analysis = analyze(open_storage(url), ["tiny"], AnalysisOptions(**FAST))
    assert list(analysis.tables) == list(TABLE_KEYS)
    built = {key for key, table in analysis.tables.items() if not table.empty}
    assert built >= {"final_landscape", "compact_diagnostics", "phase_ess", "seed_variance", "phase_mobility"}
    assert {"sampled_space", "fanova"} <= built
    document = json.loads(json.dumps(analysis.to_dict()))
    assert document["main_table"] == "final_landscape"
    assert all(math.isfinite(v) for v in analysis.timings.values())


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    env.pop("GCRL_HPO_STORAGE", None)
    env.pop("GCRL_HPO_ARTIFACTS", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def test_analyze_json_prints_the_main_table(tiny, tmp_path):
    url, _ = tiny
    result = _cli("analyze", "tiny", "--storage", url, "--json", "-t", "1", "-t", "6", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    (row,) = document["tables"]["final_landscape"]["rows"]
    assert row["max_success"] == pytest.approx(0.8) and row["rho_0.9"] == pytest.approx(0.25)
    assert document["tables"]["phase_mobility"]["rows"][0]["jaccard_1_2"] == 0.0
    assert not (tmp_path / "gcrl-hpo-data").exists()  # no artifact folder created as a side effect
    printed = _cli("analyze", "partial", "--storage", url, "-t", "1", cwd=tmp_path)
    assert printed.returncode == 0, printed.stderr
    assert "Table 1" in printed.stdout and "using phase 1 as T" in printed.stdout


def test_analyze_an_unknown_landscape_exits_2_with_a_clear_message(tiny, tmp_path):
    url, _ = tiny
    result = _cli("analyze", "nope", "--storage", url, cwd=tmp_path)
    assert result.returncode == 2
    assert "no landscape named 'nope'" in result.stderr and "tiny" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_landscape_stored_before_negative_goals_is_read_as_random_negatives_and_says_so(tmp_path):
    import optuna

    from gcrl_hpo.storage.schema import StudyAttr, study_name

    url = f"sqlite:///{tmp_path / 'old.db'}"
    build_synthetic_landscape(
        url, "old", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=_diagnostics()
    )
    build_synthetic_landscape(
        url, "new", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, diagnostics=_diagnostics()
    )
    storage = open_storage(url)
    for phase in (1, 2):  # the spec as it was stored before negative_goals existed: negatives = K only
        study = optuna.load_study(study_name=study_name("old", phase), storage=storage)
        spec = study.user_attrs[StudyAttr.SPEC]
        study.set_user_attr(
            StudyAttr.SPEC, {**spec, "diagnostics": {"batches": 10, "batch_size": 256, "negatives": 255}}
        )
    table = analyze(storage, ["old", "new"], tables=["2"]).tables["compact_diagnostics"]
    rows = {row["landscape"]: row for row in table.frame.to_dict("records")}
    assert (rows["old"]["negatives"], rows["new"]["negatives"]) == ("random", "cross")
    inputs = {line.split(":", 1)[0]: line for line in table.inputs}
    assert "random negatives (K = 255 uniformly random validation states" in inputs["old"]
    assert "as stored with the landscape" in inputs["old"] and "gcrl-hpo diagnose old" in inputs["old"]
    assert "cross-goal negatives (K = 255" in inputs["new"] and "as stored" not in inputs["new"]
    assert "the column Negatives" in table.caption  # two kinds in one table: named per row
    assert table.display.set_index("Landscape").loc["old", "Negatives"] == "random (K = 255)"
