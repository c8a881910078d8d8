"""DDPG+BC landscapes in the tables, the report, the figures and the export: the AWR-only diagnostics (ESS, Top-5,
Sat and what is derived from the AWR weights) print "n/a" with one footnote, the others print as usual."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcrl_hpo.analysis.diagnostic_figures import diagnostic_scatter_figure
from gcrl_hpo.analysis.export import results_frame
from gcrl_hpo.analysis.report import write_report
from gcrl_hpo.analysis.report_markdown import table_markdown
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import AWR_ONLY_FOOTNOTE, NOT_APPLICABLE, analyze
from gcrl_hpo.storage.rdb import open_storage

# success[phase, config, seed]; phase-2 seed means (0.4, 0.8, 0.7, 0.4): config 1 is the best of phase 2.
SUCCESS = np.array(
    [
        [[0.8, 0.6], [0.2, 0.4], [0.6, 0.6], [0.0, 0.2]],
        [[0.4, 0.4], [0.9, 0.7], [0.8, 0.6], [0.5, 0.3]],
    ]
)
FR_AUC = 0.5 + 0.1 * SUCCESS + np.array([0.0, 0.02])  # config 1 phase 2: (0.59, 0.59) → 0.59
GAP = np.arange(16, dtype=float).reshape(2, 4, 2) / 10.0  # config 1 phase 2: (1.0, 1.1) → 1.05
MRR = np.full_like(SUCCESS, 0.03)
ESS = np.array([[[0.5, 0.4], [0.3, 0.2], [0.6, 0.7], [0.1, 0.2]], [[0.2, 0.3], [0.4, 0.6], [0.5, 0.5], [0.9, 0.7]]])
NAN = np.full_like(SUCCESS, np.nan)


def _diagnostics(awr: bool) -> dict[str, np.ndarray]:
    out = {"fr_auc": FR_AUC, "gap": GAP, "mrr": MRR}
    if awr:
        out.update(ess=ESS, top5=1.0 - ESS, saturation=0.1 * ESS, train_ess_256=ESS)
    else:  # what a DDPG+BC worker stores: NaN (null) for the AWR weights' diagnostics
        out.update(ess=NAN, top5=NAN, saturation=NAN, train_ess_256=NAN)
    return out


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("ddpgbc")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    common = {"n_configs": 4, "n_phases": 2, "n_seeds": 2, "success": SUCCESS, "agent": "gciql"}
    build_synthetic_landscape(url, "iql-ddpg", extractor="ddpgbc", diagnostics=_diagnostics(False), **common)
    build_synthetic_landscape(url, "iql-awr", diagnostics=_diagnostics(True), **common)
    analysis = analyze(open_storage(url), ["iql-ddpg", "iql-awr"], tables=["2", "3", "8", "9"])
    return url, analysis


def _by_landscape(frame, name):
    rows = [r for r in frame.to_dict("records") if r.get("landscape", r.get("Landscape")) == name]
    assert len(rows) >= 1, name
    return rows


def test_the_extractor_is_read_from_the_stored_agent_config(stored):
    _, analysis = stored
    lands = {land.name: land for land in analysis.landscapes}
    assert lands["iql-ddpg"].extractor == "ddpgbc" and not lands["iql-ddpg"].awr
    assert lands["iql-awr"].extractor == "awr" and lands["iql-awr"].awr
    assert lands["iql-ddpg"].algorithm == "GCIQL (DDPG+BC)" and lands["iql-awr"].algorithm == "GCIQL"


def test_compact_table_prints_na_for_the_awr_diagnostics_of_ddpgbc_and_numbers_for_the_rest(stored):
    _, analysis = stored
    table = analysis.tables["compact_diagnostics"]
    (row,) = _by_landscape(table.frame, "iql-ddpg")
    assert row["best_config"] == 1
    assert row["fr_auc"] == pytest.approx(0.59)  # (0.5 + 0.09 + 0.0, 0.5 + 0.07 + 0.02) / 2
    assert row["gap"] == pytest.approx(1.05)
    assert row["mrr"] == pytest.approx(0.03)
    assert all(math.isnan(row[k]) for k in ("ess", "top5", "saturation"))
    (shown,) = _by_landscape(table.display, "iql-ddpg")
    assert [shown[c] for c in ("ESS", "Top-5", "Sat")] == [NOT_APPLICABLE] * 3
    assert [shown[c] for c in ("FR-AUC", "Gap", "MRR")] == ["0.590", "1.050", "0.030"]
    (awr,) = _by_landscape(table.display, "iql-awr")
    assert [awr[c] for c in ("ESS", "Top-5", "Sat")] == ["0.500", "0.500", "0.050"]  # (0.4, 0.6) etc.
    assert table.caption.count(AWR_ONLY_FOOTNOTE) == 1
    assert not any("iql-ddpg" in line for line in table.missing)  # not applicable is not missing


def test_phase_ess_and_the_weight_tables_are_na_for_ddpgbc(stored):
    _, analysis = stored
    ess = analysis.tables["phase_ess"]
    rows = _by_landscape(ess.frame, "iql-ddpg")
    assert [r["phase"] for r in rows] == [1, 2] and all(math.isnan(r["ess_mean"]) for r in rows)
    (shown,) = _by_landscape(ess.display, "iql-ddpg")
    assert {shown[f"P{p} {c}"] for p in (1, 2) for c in ("ESS", "r", "p")} == {NOT_APPLICABLE}
    awr = _by_landscape(ess.frame, "iql-awr")
    assert awr[1]["ess_mean"] == pytest.approx(ESS[1].mean())  # the AWR landscape is computed as usual
    for key in ("wmax", "normalization"):
        table = analysis.tables[key]
        (shown,) = _by_landscape(table.display, "iql-ddpg")
        values = [v for c, v in shown.items() if c not in ("Environment", "Algorithm", "Landscape", "Phase")]
        assert values and set(values) == {NOT_APPLICABLE}
        assert table.caption.count(AWR_ONLY_FOOTNOTE) == 1
        assert not any("iql-ddpg" in line for line in table.missing)


def test_awr_only_analysis_has_no_footnote(stored):
    url, _ = stored
    analysis = analyze(open_storage(url), ["iql-awr"], tables=["2", "3", "8", "9"])
    for table in analysis.tables.values():
        assert AWR_ONLY_FOOTNOTE not in table.caption
        assert NOT_APPLICABLE not in table.display.to_numpy().tolist()


def test_report_prints_na_not_nan_and_one_footnote(stored, tmp_path):
    _, analysis = stored
    write_report(analysis, tmp_path / "out", figures=False)
    text = (tmp_path / "out" / "tables" / "02_compact_diagnostics.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("|") and "iql-ddpg" in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells.count("n/a") == 3 and "nan" not in row.lower().replace("n/a", "")
    assert text.count("apply only to AWR") == 1
    latex = (tmp_path / "out" / "tables" / "02_compact_diagnostics.tex").read_text()
    body = latex.split("\\midrule")[1].split("\\bottomrule")[0]  # the table's rows
    row = next(line for line in body.splitlines() if "iql-ddpg" in line)
    assert row.count("n/a") == 3 and "nan" not in row.lower().replace("n/a", "")
    assert latex.count("apply only to AWR") == 1
    assert table_markdown(analysis.tables["phase_ess"]).count("apply only to AWR") == 1


def test_scatter_leaves_ddpgbc_out_of_the_awr_panels_and_says_so(stored):
    _, analysis = stored
    members = [(land, 2) for land in analysis.landscapes]
    result = diagnostic_scatter_figure(members, diagnostics=("fr_auc", "ess"))
    assert result.figure is not None and "apply only to AWR" in result.caption
    assert not any("iql-ddpg" in line for line in result.missing)
    # the pooled r of the ESS panel is the AWR landscape's alone: seed-mean ESS vs seed-mean success of phase 2
    assert result.stats["r_ess"] == pytest.approx(np.corrcoef(ESS[1].mean(1), SUCCESS[1].mean(1))[0, 1])
    both = np.concatenate([FR_AUC[1].mean(1), FR_AUC[1].mean(1)])
    assert result.stats["r_fr_auc"] == pytest.approx(np.corrcoef(both, np.tile(SUCCESS[1].mean(1), 2))[0, 1])


def test_export_names_the_extractor(stored):
    _, analysis = stored
    frame = results_frame(analysis.landscapes)
    assert set(frame.loc[frame["landscape"] == "iql-ddpg", "extractor"]) == {"ddpgbc"}
    assert set(frame.loc[frame["landscape"] == "iql-awr", "extractor"]) == {"awr"}
    assert frame.loc[frame["landscape"] == "iql-ddpg", "ess"].isna().all()
