"""The report folder: Markdown, LaTeX and CSV tables, PNG and PDF figures, and ``gcrl-hpo report`` as a user runs it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from gcrl_hpo.analysis.diagnostic_figures import diagnostic_scatter_figure
from gcrl_hpo.analysis.gp_fits import fit_gp_surface
from gcrl_hpo.analysis.landscape_figures import landscape_figure
from gcrl_hpo.analysis.loading import load_landscape
from gcrl_hpo.analysis.report import write_report
from gcrl_hpo.analysis.report_latex import latex_table, latex_text
from gcrl_hpo.analysis.report_markdown import markdown_table
from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tables import TABLE_KEYS, AnalysisOptions, analyze
from gcrl_hpo.storage.rdb import open_storage

FAST = AnalysisOptions(r2_boot=100, n_trees=20, pd_grid=8)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A complete 8 × 3 × 3 landscape with diagnostics and a partial one (phase 3 half done) on the same dataset."""
    root = tmp_path_factory.mktemp("report")
    url = f"sqlite:///{root / 'gcrl_hpo.db'}"
    build_synthetic_landscape(url, "rep-a", agent="gcivl", n_configs=8, n_phases=3, n_seeds=3)
    build_synthetic_landscape(url, "rep-b", agent="qrl", n_configs=8, n_phases=3, n_seeds=3, completed=[8, 8, 4])
    return url


def test_markdown_and_latex_writers():
    display = pd.DataFrame({"Environment": ["a|b", "c"], "ρ0.9": ["0.25", "–"], "R²_η": ["0.50 ± 0.12", "x_y"]})
    text = markdown_table(display)
    assert text.splitlines()[0] == "| Environment | ρ0.9 | R²_η |"
    assert text.splitlines()[1] == "|:---|---:|---:|" and "a\\|b" in text
    assert markdown_table(pd.DataFrame()) == "_(no rows)_\n"
    assert latex_text("ρ0.9") == r"$\rho_{0.9}$"
    assert latex_text("R²_η") == r"$R^2_{\eta}$"
    assert latex_text("0.50 ± 0.12") == r"0.50 $\pm$ 0.12"
    assert latex_text("x_y & 5% <0.01") == r"x\_y \& 5\% $<0.01$"
    assert latex_text("ESS w_max=20") == r"ESS $w_{\max}$=20"
    assert (
        latex_text("S̄_T(λ), ⌈0.1·|C|⌉, log₁₀ η")
        == r"$\bar{S}$\_T($\lambda$), $\lceil$0.1$\cdot$|C|$\rceil$, log$_{10}$ $\eta$"
    )
    assert latex_text("✓").isascii()
    tex = latex_table(display, caption="A caption", label="tab:x")
    assert r"\toprule" in tex and r"\bottomrule" in tex and r"\label{tab:x}" in tex
    assert tex.count(r"\midrule") == 2  # after the header, and between the two environments
    assert r"\begin{tabular}{lrr}" in tex


def test_write_report_writes_every_table_and_figure(stored, tmp_path):
    analysis = analyze(open_storage(stored), ["rep-a", "rep-b"], FAST)
    report = write_report(analysis, tmp_path / "out")
    out = tmp_path / "out"
    for number, key in enumerate(TABLE_KEYS, start=1):
        for ext in ("md", "tex", "csv"):
            assert (out / "tables" / f"{number:02d}_{key}.{ext}").is_file(), (key, ext)
    frame = pd.read_csv(out / "tables" / "01_final_landscape.csv")
    assert list(frame["landscape"]) == ["rep-a", "rep-b"] and list(frame["phase"]) == [3, 2]
    assert (out / "tables" / "05_seed_variance_summary.csv").is_file()
    for stem in ("landscape_rep-a", "landscape_rep-b", "scatter_antmaze-medium-navigate-v0"):
        image = matplotlib.image.imread(out / "figures" / f"{stem}.png")
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
        assert (out / "figures" / f"{stem}.pdf").read_bytes().startswith(b"%PDF")
    index = (out / "index.md").read_text()
    assert "rep-b: phase 3: 4/8 configurations (incomplete)" in index
    assert "](figures/landscape_rep-a.png)" in index and "### Table 11: fANOVA" in index
    assert (out / "analysis.json").is_file() and (out / "tables" / "all_tables.tex").is_file()
    assert Path("index.md") in report.files and all(not p.is_absolute() for p in report.files)
    assert "missing: rep-b" in (out / "tables" / "04_advantage_rank.tex").read_text()
    for tex in (out / "tables").glob("*.tex"):
        assert tex.read_text().isascii(), tex.name  # pdflatex-safe


def test_figures_are_built_without_pyplot(stored):
    land = load_landscape(open_storage(stored), "rep-b")
    result = landscape_figure(land)
    assert result.figure is not None and len(result.figure.axes) == 4  # 3 phases + colour bar
    assert any("phase 3: 4/8" in line for line in result.missing)
    scatter = diagnostic_scatter_figure([(land, 2)])
    assert scatter.figure is not None and set(scatter.stats) >= {"r_ess", "p_fr_auc"}
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-5, -2, 20), rng.uniform(0, 30, 20)
    surface = fit_gp_surface(x, y, np.sin(x) + 0.01 * y, grid=12)
    assert surface.z.shape == (12, 12) and np.all(np.isfinite(surface.z))


def test_report_command_writes_the_folder(stored, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    env.pop("GCRL_HPO_STORAGE", None)
    env.pop("GCRL_HPO_ARTIFACTS", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    out = tmp_path / "report"
    command = [str(script), "report", "rep-a", "--storage", stored, "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "report written to" in result.stdout
    assert {p.suffix for p in (out / "tables").iterdir()} == {".md", ".tex", ".csv"}
    assert matplotlib.image.imread(out / "figures" / "landscape_rep-a.png").shape[2] in (3, 4)
    assert (out / "figures" / "landscape_rep-a.pdf").stat().st_size > 1000
    assert (out / "index.md").is_file()
