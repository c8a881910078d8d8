"""Writing an :class:`~gcrl_hpo.analysis.tables.Analysis` as a report folder: Markdown, LaTeX, CSV and figures
(the tables' Markdown from :mod:`gcrl_hpo.analysis.report_markdown`, their LaTeX from
:mod:`gcrl_hpo.analysis.report_latex`).

Layout of ``write_report(analysis, out)``::

    out/
      index.md                      what was analysed, what is missing, every table inline, every figure linked
      analysis.json                 Analysis.to_dict(): all tables' numbers, missing items and notes
      tables/NN_<key>.md            the table in the paper's layout (Markdown pipe table, caption, missing, notes)
      tables/NN_<key>.tex           the same as a booktabs LaTeX table (needs \\usepackage{booktabs})
      tables/NN_<key>.csv           the table's numbers (machine form, one column per quantity)
      tables/NN_<key>_summary.csv   per-environment summary, where the table has one (5, 6, 11)
      tables/all_tables.tex         every table, to \\input{} in a paper
      figures/landscape_<name>.png|pdf     response surfaces per phase (one figure per landscape; a 2-D slice of
                                           a landscape with more axes)
      figures/scatter_<environment>.png|pdf  diagnostics vs. success per configuration (one per environment)
      figures/agents_<environment>.png|pdf   the landscapes of one environment side by side: breadth ρ_ε and the
                                            success profile (with two landscapes or more there)
      figures/score_geometry_<name>.png|pdf  score vs. goal distance hexbins (after ``gcrl-hpo diagnose``)
      figures/learning_curves_<name>_phase-<i>.png|pdf  each phase's training scalars per configuration

A table with no rows is still written (its missing items say why); a figure with nothing to draw is not, and the
index says why. Nothing is printed.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.analysis.report_latex import table_latex
from gcrl_hpo.analysis.report_markdown import markdown_table, table_markdown
from gcrl_hpo.analysis.tables import Analysis, Table
from gcrl_hpo.errors import GcrlHpoError

__all__ = [
    "FIGURE_FORMATS",
    "Report",
    "ReportError",
    "write_report",
    "write_table",
]

#: The formats every figure is written in.
FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf")


class ReportError(GcrlHpoError):
    """The report folder cannot be written."""


@dataclass
class Report:
    """What :func:`write_report` wrote: the folder, every file (relative to it), the figures' missing items, and the
    seconds each step took."""

    out: Path
    files: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------------------------
# Files


def _stem(table: Table) -> str:
    return f"{table.number:02d}_{table.key}"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def write_table(table: Table, folder: Path) -> list[Path]:
    """Write ``NN_<key>.md``, ``.tex``, ``.csv`` (and ``_summary.csv``) into ``folder``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = _stem(table)
    paths = [folder / f"{stem}.md", folder / f"{stem}.tex", folder / f"{stem}.csv"]
    paths[0].write_text(table_markdown(table, heading_level=1), encoding="utf-8")
    paths[1].write_text(table_latex(table), encoding="utf-8")
    table.frame.to_csv(paths[2], index=False)
    if table.summary is not None:
        path = folder / f"{stem}_summary.csv"
        table.summary.to_csv(path, index=False)
        paths.append(path)
    return paths


def json_safe(value: Any) -> Any:
    """``value`` with NaN/inf floats as ``None`` (JSON has no NaN), recursively through dicts, lists and tuples."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def _figures(
    analysis: Analysis,
    folder: Path,
    report: Report,
    formats: Sequence[str],
    store: Any | None = None,
    landscape_axes: Sequence[str] | None = None,
) -> list[tuple[str, str, Path]]:
    drawn: list[tuple[str, str, Path]] = []
    for land in analysis.landscapes:
        drawn.extend(_landscape_surfaces(land, analysis, folder, report, formats, landscape_axes))
    by_env: dict[str, list[tuple[LandscapeData, int]]] = {}
    for land in analysis.landscapes:
        target = analysis.targets.get(land.name)
        if target is not None:
            by_env.setdefault(land.environment, []).append((land, target))
    for env, members in sorted(by_env.items()):
        drawn.extend(_diagnostic_scatter(env, members, folder, report, formats))
    for env, members in sorted(by_env.items()):
        if len(members) >= 2:
            drawn.extend(_agents_comparison(env, members, folder, report, formats))
    for land in analysis.landscapes:
        drawn.extend(_score_geometry(land, folder, report, formats, store))
        drawn.extend(_learning_curves(land, folder, report, formats, store))
    return drawn


def _landscape_surfaces(land, analysis: Analysis, folder: Path, report: Report, formats, landscape_axes):
    """One landscape's surface figure, on ``landscape_axes`` where it sweeps them (else its default axes)."""
    from gcrl_hpo.analysis.landscape_figures import landscape_figure

    start = time.perf_counter()
    axes = landscape_axes
    if axes is not None and not set(axes) <= set(land.axis_names):
        pinned = {axis.name for axis in land.pinned_axes}
        absent = [a for a in axes if a not in land.axis_names]
        why = ", ".join(f"{a} (pinned)" if a in pinned else a for a in absent)
        report.missing.append(
            f"figure landscape_{land.name}: has no swept axis {why} (its swept axes: "
            f"{', '.join(land.axis_names)}); drawn on its default axes"
        )
        axes = None
    result = landscape_figure(land, seed=analysis.options.seed, axes=axes)
    stem = folder / f"landscape_{_safe(land.name)}"
    drawn = []
    if result.figure is not None:
        for fmt in formats:
            result.figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
            report.files.append(stem.with_suffix(f".{fmt}"))
        title = f"Landscape surfaces: {land.name} ({land.algorithm}, {land.environment})"
        drawn.append((title, result.caption, stem))
    else:
        report.missing.append(f"figure landscape_{land.name}: nothing to draw")
    report.missing.extend(f"figure landscape_{land.name}: {line}" for line in result.missing)
    report.timings[f"figure landscape {land.name}"] = time.perf_counter() - start
    return drawn


def _diagnostic_scatter(env: str, members, folder: Path, report: Report, formats):
    """One environment's success-against-diagnostics scatter, pooled over its landscapes."""
    from gcrl_hpo.analysis.diagnostic_figures import diagnostic_scatter_figure

    start = time.perf_counter()
    result = diagnostic_scatter_figure(members)
    stem = folder / f"scatter_{_safe(env)}"
    drawn = []
    if result.figure is not None:
        for fmt in formats:
            result.figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
            report.files.append(stem.with_suffix(f".{fmt}"))
        pooled = ", ".join(f"{key[2:]} r = {value:.2f}" for key, value in result.stats.items() if key.startswith("r_"))
        caption = f"Pooled Pearson {pooled}." + (f" {result.caption}" if result.caption else "")
        drawn.append((f"Diagnostics vs. success per configuration: {env}", caption, stem))
    else:
        report.missing.append(f"figure scatter_{env}: nothing to draw (no per-seed diagnostics)")
    report.missing.extend(f"figure scatter_{env}: {line}" for line in result.missing)
    report.timings[f"figure scatter {env}"] = time.perf_counter() - start
    return drawn


def _agents_comparison(
    env: str, members: list[tuple[LandscapeData, int]], folder: Path, report: Report, formats: Sequence[str]
) -> list[tuple[str, str, Path]]:
    """The agents' breadth and success profiles on one environment (two landscapes or more)."""
    from gcrl_hpo.analysis.comparison import agents_comparison_figure

    start = time.perf_counter()
    result = agents_comparison_figure(members)
    report.missing.extend(f"figure agents_{env}: {line}" for line in result.missing)
    report.timings[f"figure agents {env}"] = time.perf_counter() - start
    if result.figure is None:
        return []
    stem = folder / f"agents_{_safe(env)}"
    for fmt in formats:
        result.figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
        report.files.append(stem.with_suffix(f".{fmt}"))
    areas = ", ".join(f"{k.removeprefix('rho_area ')} {v:.2f}" for k, v in result.stats.items() if k.startswith("rho_"))
    caption = (
        "Left: ρ_ε, the share of configurations within ε of the landscape's best, for ε from 0 to 1; right: the "
        f"configurations' seed-mean success, best first. Area under ρ_ε: {areas}. Table 1 gives the same as numbers."
    )
    return [(f"The agents' landscapes on {env}", caption, stem)]


def _learning_curves(
    land: LandscapeData, folder: Path, report: Report, formats: Sequence[str], store: Any | None
) -> list[tuple[str, str, Path]]:
    """One learning-curves figure per phase with results, from the trials' curves artifacts."""
    from gcrl_hpo.analysis.curves import curves_figure, curves_figure_name, load_phase_curves

    drawn = []
    for phase in land.phases_with_results():
        key = f"figure {curves_figure_name(land.name, phase)}"
        if store is None:
            report.missing.append(f"{key}: no artifact store given (--artifacts)")
            continue
        start = time.perf_counter()
        curves = load_phase_curves(land, phase, store)
        report.missing.extend(f"{key}: {line}" for line in curves.missing)
        figure = curves_figure(curves)
        if figure is None:
            continue
        stem = folder / Path(curves_figure_name(_safe(land.name), phase)).stem
        for fmt in formats:
            figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
            report.files.append(stem.with_suffix(f".{fmt}"))
        report.timings[key] = time.perf_counter() - start
        median = curves.median()
        caption = (
            f"Training scalars of phase {phase}, seed means per configuration: the best (config {curves.best}) in "
            f"red, the median by success (config {median.config_index if median else '–'}) dashed, the others grey; "
            "× marks a diverged member's last finite point. The y range is the 1st–99th percentile of the values."
        )
        drawn.append((f"Learning curves: {land.name}, phase {phase}", caption, stem))
    return drawn


def _score_geometry(
    land: LandscapeData, folder: Path, report: Report, formats: Sequence[str], store: Any | None
) -> list[tuple[str, str, Path]]:
    """The hexbin of the score geometry ``gcrl-hpo diagnose`` stored for ``land`` (none: say how to get it)."""
    from gcrl_hpo.analysis.score_geometry import score_geometry_plot, stored_score_geometries

    key = f"figure score_geometry_{land.name}"
    if store is None:
        report.missing.append(f"{key}: no artifact store given (--artifacts)")
        return []
    start = time.perf_counter()
    geometries, problems = stored_score_geometries(land.record, store)
    report.missing.extend(f"{key}: {line}" for line in problems)
    if not geometries:
        report.missing.append(f"{key}: not computed yet; run `gcrl-hpo diagnose {land.name}`")
        return []
    result = score_geometry_plot(land.name, land.agent, land.environment, geometries)
    report.timings[key] = time.perf_counter() - start
    if result.figure is None:
        report.missing.extend(f"{key}: {line}" for line in result.missing)
        return []
    stem = folder / f"score_geometry_{_safe(land.name)}"
    for fmt in formats:
        result.figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
        report.files.append(stem.with_suffix(f".{fmt}"))
    caption = (
        "Hexbin density of the state–goal score over the cross-product of a validation batch's states and goals "
        "against their distance, for each phase's best configuration (seeds pooled); a distance-aligned score falls."
    )
    return [(f"Score geometry across goal distance: {land.name} ({land.algorithm}, {land.environment})", caption, stem)]


def _status_frame(analysis: Analysis) -> pd.DataFrame:
    """The index's landscape table: per landscape its algorithm, environment, phases done, completeness and T."""
    return pd.DataFrame(
        [
            {
                "Landscape": land.name,
                "Algorithm": land.algorithm,
                "Environment": land.environment,
                "Phases": " ".join(
                    f"{p.phase}:{p.configs_done}/{p.design_size}" if p.exists else f"{p.phase}:–" for p in land.phases
                ),
                "Complete": "yes" if land.complete else "no",
                "T (analysed)": "–" if analysis.targets.get(land.name) is None else str(analysis.targets[land.name]),
            }
            for land in analysis.landscapes
        ]
    )


def _provenance_lines(landscapes: Sequence[LandscapeData]) -> list[str]:
    """The index's provenance section: one line per landscape with a recorded provenance (none: no section)."""
    recorded = [(land.name, land.provenance) for land in landscapes if land.provenance]
    if not recorded:
        return []
    lines = ["## Provenance\n"]
    for name, where in recorded:
        libraries = ", ".join(f"{k} {v}" for k, v in (where.get("libraries") or {}).items() if v)
        revision = where.get("git_revision") or "not a checkout"
        device = where.get("device_name") or where.get("device") or "?"
        lines.append(
            f"- {name}: gcrl-hpo {where.get('gcrl_hpo')} ({revision}), Python {where.get('python')}, {libraries}; "
            f"{where.get('cpu')} × {where.get('cpu_count')}, device {device}\n"
        )
    return lines


def _table_lines(tables: Sequence[Table]) -> list[str]:
    """The index's tables section: every table inline with links to its files."""
    lines = ["## Tables\n"]
    for table in tables:
        stem = _stem(table)
        links = f"[CSV](tables/{stem}.csv) · [LaTeX](tables/{stem}.tex) · [Markdown](tables/{stem}.md)"
        lines.append(table_markdown(table, heading_level=3) + f"\n{links}\n")
    return lines


def _figure_lines(figures: list[tuple[str, str, Path]], out: Path) -> list[str]:
    """The index's figures section: each drawn figure's title, PNG, caption and PDF link (relative to ``out``)."""
    lines = ["## Figures\n"]
    if not figures:
        lines.append("No figures.\n")
    for title, caption, stem in figures:
        rel = stem.relative_to(out).as_posix()
        lines.append(f"### {title}\n\n![{title}]({rel}.png)\n\n{caption} [PDF]({rel}.pdf)\n")
    return lines


def _index(analysis: Analysis, report: Report, figures: list[tuple[str, str, Path]], out: Path) -> str:
    """The Markdown of ``index.md``: landscapes, provenance, missing items, notes, every table and every figure."""
    names = ", ".join(land.name for land in analysis.landscapes)
    lines = [f"# gcrl-hpo report: {names}\n"]
    lines.append(
        "Generated from the storage alone. All numbers come from the raw configuration evaluations; the "
        "landscape surfaces are Gaussian-process fits for visualisation only.\n"
    )
    lines += ["## Landscapes\n", markdown_table(_status_frame(analysis))]
    lines += _provenance_lines(analysis.landscapes)
    missing = analysis.missing + report.missing
    lines.append("## Missing\n")
    lines.append("".join(f"- {line}\n" for line in missing) if missing else "Nothing: every table is complete.\n")
    if analysis.notes:
        lines += ["## Notes\n", "".join(f"- {line}\n" for line in analysis.notes)]
    lines += _table_lines(list(analysis.tables.values()))
    lines += _figure_lines(figures, out)
    return "\n".join(lines)


def write_report(
    analysis: Analysis,
    out: str | Path,
    figures: bool = True,
    formats: Sequence[str] = FIGURE_FORMATS,
    artifact_store: Any | None = None,
    landscape_axes: Sequence[str] | None = None,
) -> Report:
    """Write the report folder ``out`` (created; existing files of the same names are replaced). See the layout in
    the module docstring. ``artifact_store`` is where the stored score geometry (``gcrl-hpo diagnose``) is read from.
    ``landscape_axes``: the two axes of the landscape figures' 2-D slice (see
    :func:`~gcrl_hpo.analysis.landscape_figures.landscape_figure`; a landscape without them is drawn on its default
    axes and the index says so).
    Raises :class:`ReportError` when the folder cannot be written."""
    out = Path(out)
    report = Report(out=out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        tables_dir, figures_dir = out / "tables", out / "figures"
        start = time.perf_counter()
        for table in analysis.tables.values():
            report.files.extend(write_table(table, tables_dir))
        combined = tables_dir / "all_tables.tex"
        combined.write_text(
            "% gcrl-hpo tables (\\usepackage{booktabs, graphicx})\n"
            + "\n".join(f"\\input{{tables/{_stem(t)}.tex}}" for t in analysis.tables.values())
            + "\n",
            encoding="utf-8",
        )
        report.files.append(combined)
        report.timings["write tables"] = time.perf_counter() - start
        drawn: list[tuple[str, str, Path]] = []
        if figures:
            figures_dir.mkdir(parents=True, exist_ok=True)
            drawn = _figures(analysis, figures_dir, report, formats, artifact_store, landscape_axes)
        start = time.perf_counter()
        (out / "analysis.json").write_text(
            json.dumps(json_safe(analysis.to_dict()), indent=2, ensure_ascii=False), encoding="utf-8"
        )
        (out / "index.md").write_text(_index(analysis, report, drawn, out), encoding="utf-8")
        report.files += [out / "analysis.json", out / "index.md"]
        report.timings["write index"] = time.perf_counter() - start
    except OSError as err:
        raise ReportError(f"cannot write the report into {out}: {err}. Fix: pass a writable --out folder") from None
    report.files = [path.relative_to(out) for path in report.files]
    return report
