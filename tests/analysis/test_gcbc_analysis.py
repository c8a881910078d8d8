"""GCBC landscapes in the tables, the report and the figures: GCBC learns no value, so every extraction diagnostic
prints "n/a" with one footnote while success, breadth and the rows that need no value print as usual; its α is
pinned (not an axis)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcrl_hpo.analysis.diagnostic_figures import diagnostic_scatter_figure
from gcrl_hpo.analysis.report import write_report
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AWR_ONLY_FOOTNOTE, NOT_APPLICABLE, VALUE_FREE_FOOTNOTE, analyze
from gcrl_hpo.storage.rdb import open_storage

# success[phase, config, seed]; phase-2 seed means (0.4, 0.8, 0.7, 0.4): config 1 is the best of phase 2.
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
    ]
)
NAN = np.full_like(SUCCESS, np.nan)
DIAGNOSTICS = ("fr_auc", "gap", "mrr", "ess", "top5", "saturation", "train_ess_256")


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("gcbc")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    # what a GCBC worker stores: NaN (null) for every diagnostic
    build_synthetic_landscape(url, "bc", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, agent="gcbc",
                              diagnostics=dict.fromkeys(DIAGNOSTICS, NAN))  # fmt: skip
    return url, analyze(open_storage(url), ["bc"], tables=["1", "2", "3"])


def test_the_landscape_is_gcbc_with_alpha_pinned(stored):
    _, analysis = stored
    (land,) = analysis.landscapes
    assert land.algorithm == "GCBC" and not land.has_value and not land.awr
    assert [axis.name for axis in land.axes] == ["learning_rate"]
    assert [(axis.name, axis.low, axis.high) for axis in land.pinned_axes] == [("awr_temperature", 0.0, 0.0)]


def test_compact_table_is_na_for_every_diagnostic_with_one_footnote(stored):
    _, analysis = stored
    table = analysis.tables["compact_diagnostics"]
    (row,) = table.frame.to_dict("records")
    assert row["best_config"] == 1
    assert all(math.isnan(row[k]) for k in ("fr_auc", "gap", "mrr", "ess", "top5", "saturation"))
    (shown,) = table.display.to_dict("records")
    assert [shown[c] for c in ("FR-AUC", "Gap", "MRR", "ESS", "Top-5", "Sat")] == [NOT_APPLICABLE] * 6
    assert table.caption.count(VALUE_FREE_FOOTNOTE) == 1 and AWR_ONLY_FOOTNOTE not in table.caption


def test_report_prints_na_not_nan_and_one_footnote_and_draws_its_figures(stored, tmp_path):
    url, _ = stored
    analysis = analyze(open_storage(url), ["bc"])  # every table
    write_report(analysis, tmp_path / "out")
    text = (tmp_path / "out" / "tables" / "02_compact_diagnostics.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("|") and "GCBC" in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells.count("n/a") == 6 and "nan" not in row.lower().replace("n/a", "")
    assert text.count("GCBC learns no value") == 1
    assert list((tmp_path / "out").rglob("*.png"))  # the success figures are drawn


def test_the_advantage_rank_table_is_na_with_the_footnote(stored):
    url, _ = stored
    table = analyze(open_storage(url), ["bc"], tables=["4"]).tables["advantage_rank"]
    (shown,) = table.display.to_dict("records")
    assert [shown["Seed r"], shown["Oracle r"]] == [NOT_APPLICABLE] * 2
    assert table.caption.count(VALUE_FREE_FOOTNOTE) == 1


def test_scatter_leaves_gcbc_out_of_every_panel_and_says_so(stored, tmp_path):
    url, _ = stored
    build_synthetic_landscape(url, "vl", n_configs=4, n_phases=2, n_seeds=2, success=SUCCESS, agent="gcivl",
                              diagnostics=True)  # fmt: skip
    lands = {land.name: land for land in analyze(open_storage(url), ["bc", "vl"], tables=["1"]).landscapes}
    both = diagnostic_scatter_figure([(lands["bc"], 2), (lands["vl"], 2)], diagnostics=("fr_auc", "ess"))
    alone = diagnostic_scatter_figure([(lands["vl"], 2)], diagnostics=("fr_auc", "ess"))
    assert "Every panel leaves out GCBC: it learns no value" in both.caption
    assert both.stats == pytest.approx(alone.stats) and not any("bc phase" in line for line in both.missing)
