"""All six agents' landscapes on one dataset in one report: table 1 has a row per agent, and one figure compares
their breadth (ρ_ε) and success profiles, its numbers pinned by hand."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.analysis.comparison import EPSILON_GRID, agents_comparison_figure
from gcrl_hpo.analysis.report import write_report
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import analyze
from gcrl_hpo.storage.rdb import open_storage

AGENTS = ("gciql", "gcivl", "qrl", "crl", "hiql", "gcbc")
# seed-mean success of the 4 configurations per agent (2 seeds each, equal, so the means are these)
MEANS = {
    "gciql": [0.8, 0.7, 0.2, 0.0],
    "gcivl": [0.5, 0.5, 0.5, 0.5],
    "qrl": [0.9, 0.1, 0.0, 0.0],
    "crl": [0.4, 0.3, 0.35, 0.1],
    "hiql": [0.6, 0.55, 0.5, 0.3],
    "gcbc": [0.2, 0.1, 0.0, 0.05],
}


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('six') / 'gcrl_hpo.db'}"
    for agent in AGENTS:
        success = np.repeat(np.array(MEANS[agent])[None, :, None], 2, axis=2)  # [1 phase, 4 configs, 2 seeds]
        build_synthetic_landscape(url, f"six-{agent}", agent=agent, dataset="cube-single-play-v0", n_configs=4,
                                  n_phases=1, n_seeds=2, success=success, diagnostics=agent != "gcbc")  # fmt: skip
    return url, analyze(open_storage(url), [f"six-{a}" for a in AGENTS], tables=["1", "2"])


def hand_rho_area(means: list[float]) -> float:
    """The mean over ε ∈ {0, 0.01, …, 1} of the share of configurations with S̄ ≥ ε · max S̄."""
    best = max(means)
    return float(np.mean([np.mean([m >= eps * best - 1e-9 for m in means]) for eps in np.linspace(0, 1, 101)]))


def test_table_1_has_one_row_per_agent(stored):
    _, analysis = stored
    rows = analysis.tables["final_landscape"].display.to_dict("records")
    assert sorted(r["Algorithm"] for r in rows) == ["CRL", "GCBC", "GCIQL", "GCIVL", "HIQL", "QRL"]


def test_the_comparison_figure_s_numbers_are_the_hand_computed_ones(stored):
    _, analysis = stored
    members = [(land, 1) for land in analysis.landscapes]
    result = agents_comparison_figure(members)
    assert result.figure is not None and EPSILON_GRID.size == 101
    for land in analysis.landscapes:
        means = MEANS[land.agent]
        assert result.stats[f"rho_area {land.algorithm}"] == pytest.approx(hand_rho_area(means), abs=1e-9)
        assert result.stats[f"max_success {land.algorithm}"] == pytest.approx(max(means))
    # GCIVL's flat landscape is as broad as can be; QRL's needle is not
    assert result.stats["rho_area GCIVL"] == 1.0 and result.stats["rho_area QRL"] < 0.4


def test_the_report_draws_the_comparison_once_for_the_dataset(stored, tmp_path):
    _, analysis = stored
    report = write_report(analysis, tmp_path / "out")
    assert (tmp_path / "out" / "figures" / "agents_cube-single-play-v0.png").exists()
    index = (tmp_path / "out" / "index.md").read_text()
    assert index.count("### The agents' landscapes on cube-single-play-v0") == 1
    assert not [line for line in report.missing if line.startswith("figure agents_")]
