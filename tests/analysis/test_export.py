"""The tidy export: one row per (landscape, phase, configuration, seed), from ``gcrl_hpo.load_results`` and
``gcrl-hpo export`` (CSV and Parquet), against the values stored."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import gcrl_hpo
from gcrl_hpo.analysis.export import RESULT_COLUMNS, write_results
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.errors import GcrlHpoError

P, N, K = 2, 4, 3


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    rng = np.random.default_rng(7)
    success = rng.integers(0, 11, size=(P, N, K)) / 10.0
    r_dist = rng.uniform(size=(P, N, K))
    diagnostics = {name: rng.uniform(size=(P, N, K)) for name in ("fr_auc", "ess", "train_ess_256")}
    diagnostics["ess"][1, 2, 0] = np.nan  # a seed not evaluated
    a = build_synthetic_landscape(
        url, "ex-a", n_configs=N, n_phases=P, n_seeds=K, success=success, r_dist=r_dist, diagnostics=diagnostics
    )
    b = build_synthetic_landscape(
        url, "ex-b", agent="qrl", n_configs=N, n_phases=P, n_seeds=K, diagnostics=False, completed=[N, 2]
    )
    return url, root, a, b


def test_load_results_has_one_row_per_member_with_the_stored_values(stored):
    url, _, a, _ = stored
    frame = gcrl_hpo.load_results(url, "ex-a")
    assert list(frame.columns[: len(RESULT_COLUMNS)]) == list(RESULT_COLUMNS)
    assert list(frame.columns[len(RESULT_COLUMNS) :]) == ["fr_auc", "ess", "train_ess_256"]
    assert len(frame) == P * N * K
    assert set(frame["agent"]) == {"gcivl"} and set(frame["dataset"]) == {"antmaze-medium-navigate-v0"}
    for _, row in frame.iterrows():
        t, c, k = row["phase"] - 1, row["config_index"], row["seed"]
        assert row["success"] == a.success[t, c, k] and row["r_dist"] == pytest.approx(a.r_dist[t, c, k])
        assert row["learning_rate"] == pytest.approx(a.learning_rate[c])
        assert row["awr_temperature"] == pytest.approx(a.awr_temperature[c])
        for name, values in a.diagnostics.items():
            expected = values[t, c, k]
            assert (np.isnan(row[name]) and np.isnan(expected)) or row[name] == pytest.approx(expected), name
    assert frame["diverged"].dtype == bool and not frame["diverged"].any()
    assert frame["diverged_at"].isna().all() and frame["steps"].dtype == "int64"
    assert frame.groupby(["phase", "config_index"])["trial_number"].nunique().eq(1).all()
    # seed-means of the export are the trial values (S̄_t(λ))
    means = frame.groupby(["phase", "config_index"])["success"].mean().to_numpy()
    np.testing.assert_allclose(means, a.success.mean(axis=2).reshape(-1))


def test_several_landscapes_and_partial_phases(stored):
    url, _, _, _ = stored
    frame = gcrl_hpo.load_results(url, ["ex-a", "ex-b", "ex-a"])
    assert frame.groupby("landscape").size().to_dict() == {"ex-a": P * N * K, "ex-b": (N + 2) * K}
    assert frame[frame["landscape"] == "ex-b"]["fr_auc"].isna().all()  # no diagnostics stored there
    with pytest.raises(GcrlHpoError, match="no landscape named 'nope'"):
        gcrl_hpo.load_results(url, "nope")
    with pytest.raises(GcrlHpoError, match=".csv or a .parquet"):
        write_results(frame, Path("out.xlsx"))


def test_the_default_storage_is_the_working_directorys(stored, monkeypatch):
    url, root, _, _ = stored
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    monkeypatch.chdir(root)
    with pytest.raises(GcrlHpoError, match="gcrl-hpo-data"):  # read-only: a storage that does not exist is named
        gcrl_hpo.load_results(None, "ex-a")
    assert not (root / "gcrl-hpo-data").exists()
    monkeypatch.setenv("GCRL_HPO_STORAGE", url)
    assert len(gcrl_hpo.load_results(None, "ex-a")) == P * N * K


def test_export_command_writes_csv_and_parquet_that_read_back_the_same_frame(stored):
    url, root, _, _ = stored
    expected = gcrl_hpo.load_results(url, ["ex-a", "ex-b"])
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("GCRL_HPO_STORAGE", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    out = root / "out" / "results.parquet"
    result = subprocess.run(
        [str(script), "export", "ex-a", "ex-b", "--storage", url, "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=root,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert f"{len(expected)} rows" in result.stdout
    pd.testing.assert_frame_equal(pd.read_parquet(out), expected)
    csv = write_results(expected, root / "out" / "results.csv")
    back = pd.read_csv(csv, dtype={"diagnostics_source": str}, keep_default_na=True)
    pd.testing.assert_frame_equal(
        back.drop(columns=["diverged_at", "diagnostics_source"]),
        expected.drop(columns=["diverged_at", "diagnostics_source"]),
        check_dtype=False,
    )
