"""HIQL landscapes in the analysis: its two levels' ESS, Top-5 and Sat get columns of their own in table 2 and the
export (n/a for a one-level agent beside it), with one caption note; its axis names read α_h and α_l."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.analysis.export import results_frame
from gcrl_hpo.analysis.labels import axis_label
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import NOT_APPLICABLE, analyze
from gcrl_hpo.analysis.tables.core import LEVELS_FOOTNOTE
from gcrl_hpo.storage.rdb import open_storage

# success[phase, config, seed]: config 1 is the best of phase 2 (seed means 0.4, 0.8, 0.7, 0.4)
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
    ]
)
BASE = {"fr_auc": 0.6 + 0 * SUCCESS, "gap": SUCCESS, "mrr": 0.03 + 0 * SUCCESS, "ess": 0.5 + 0 * SUCCESS,
        "top5": 0.2 + 0 * SUCCESS, "saturation": 0 * SUCCESS}  # fmt: skip
LOW_ESS = np.arange(16, dtype=float).reshape(2, 4, 2) / 20.0  # config 1 phase 2: (0.5, 0.55) → 0.525
HIGH_ESS = 1.0 - LOW_ESS  # → 0.475
LEVELS = {"low_ess": LOW_ESS, "low_top5": 0.1 + 0 * SUCCESS, "low_saturation": 0 * SUCCESS,
          "high_ess": HIGH_ESS, "high_top5": 0.3 + 0 * SUCCESS, "high_saturation": 0.02 + 0 * SUCCESS}  # fmt: skip


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('hiql') / 'gcrl_hpo.db'}"
    common = {"n_configs": 4, "n_phases": 2, "n_seeds": 2, "success": SUCCESS}
    build_synthetic_landscape(url, "hi", agent="hiql", diagnostics={**BASE, **LEVELS}, **common)
    build_synthetic_landscape(url, "vl", agent="gcivl", diagnostics=BASE, **common)
    return url, analyze(open_storage(url), ["hi", "vl"], tables=["2"])


def test_table_2_has_hiql_s_level_columns_and_na_for_gcivl(stored):
    _, analysis = stored
    table = analysis.tables["compact_diagnostics"]
    rows = {r["landscape"]: r for r in table.frame.to_dict("records")}
    assert rows["hi"]["low_ess"] == pytest.approx(0.525) and rows["hi"]["high_ess"] == pytest.approx(0.475)
    shown = {r["Landscape"]: r for r in table.display.to_dict("records")}
    assert [shown["hi"][c] for c in ("ESS_l", "ESS_h", "Top-5_l", "Sat_h")] == ["0.525", "0.475", "0.100", "0.020"]
    assert [shown["vl"][c] for c in ("ESS_l", "ESS_h")] == [NOT_APPLICABLE] * 2
    assert shown["vl"]["ESS"] == "0.500" and table.caption.count(LEVELS_FOOTNOTE) == 1


def test_one_level_landscapes_alone_have_no_level_columns(stored):
    url, _ = stored
    table = analyze(open_storage(url), ["vl"], tables=["2"]).tables["compact_diagnostics"]
    assert "ESS_l" not in table.display.columns and LEVELS_FOOTNOTE not in table.caption


def test_the_export_carries_both_levels_and_the_axis_labels_name_them(stored):
    _, analysis = stored
    frame = results_frame(analysis.landscapes)
    hi = frame[frame["landscape"] == "hi"]
    assert {"low_ess", "high_ess", "low_top5", "high_saturation"} <= set(frame.columns)
    assert hi["low_ess"].notna().all() and frame[frame["landscape"] == "vl"]["low_ess"].isna().all()
    assert (axis_label("high_alpha"), axis_label("low_alpha")) == ("α_h", "α_l")
