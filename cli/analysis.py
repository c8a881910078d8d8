"""``gcrl-hpo analyze / report``: the paper's tables and figures for one landscape or a suite (``report`` of a tuning
study goes to :mod:`gcrl_hpo.cli.tuning_report`); the library computes and writes, this renders."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import typer

from gcrl_hpo.cli.analysis_tables import print_missing, rich_table
from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption
from gcrl_hpo.cli.tuning_report import write_tuning_study_report

LandscapesArgument = typer.Argument(
    ...,
    metavar="LANDSCAPE...",
    help="One landscape, or several analysed together as a suite (one row per agent × environment).",
)
PhaseOption = typer.Option(
    None,
    "--phase",
    min=1,
    help="Analyse this phase as the final phase T (default: the last phase if complete, else the last complete one).",
    show_default=False,
)
TablesOption = typer.Option(
    None,
    "--table",
    "-t",
    help="Only these tables (number 1–11 or key, e.g. -t 1 -t fanova); all by default.",
    show_default=False,
)
DiagnosticsOption = typer.Option(
    "auto",
    "--diagnostics",
    help="Which diagnostics: auto (recomputed by gcrl-hpo diagnose where present, else the trial-time ones), "
    "trial, or recomputed.",
)


def _artifact_store(uri: str | None) -> Any | None:
    """The artifact store if one was named (``--artifacts``/env) or the default folder exists; else ``None``
    (analysis never creates an artifact folder as a side effect)."""
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.urls import resolve_artifact_uri

    if uri is None and not os.environ.get("GCRL_HPO_ARTIFACTS"):
        default = Path(resolve_artifact_uri(None))
        if not default.is_dir():
            return None
    return open_artifact_store(uri)


def _run_analysis(
    landscapes: list[str],
    phase: int | None,
    tables: list[str] | None,
    storage: str | None,
    artifacts: str | None,
    diagnostics: str = "auto",
) -> Any:
    from gcrl_hpo.analysis.diagnostic_sources import DIAGNOSTIC_SOURCES
    from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
    from gcrl_hpo.errors import GcrlHpoError
    from gcrl_hpo.storage.rdb import open_storage

    if diagnostics not in DIAGNOSTIC_SOURCES:
        raise GcrlHpoError(f"--diagnostics {diagnostics!r}: use one of {', '.join(DIAGNOSTIC_SOURCES)}")
    rdb = open_storage(storage, create=False)
    options = AnalysisOptions(phase=phase, diagnostics=diagnostics)
    return analyze(rdb, landscapes, options, artifact_store=_artifact_store(artifacts), tables=tables)


def _slice_axes(text: str | None, analysis: Any) -> tuple[str, str] | None:
    """``--axes a,b`` as two axis names that at least one analysed landscape has (else a GcrlHpoError naming them)."""
    from gcrl_hpo.errors import GcrlHpoError

    if text is None:
        return None
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if len(names) != 2 or names[0] == names[1]:
        raise GcrlHpoError(f"--axes {text!r}: name two different axes, e.g. --axes learning_rate,expectile")
    if not any(set(names) <= set(land.axis_names) for land in analysis.landscapes):
        known = sorted({name for land in analysis.landscapes for name in land.axis_names})
        raise GcrlHpoError(f"--axes {text!r}: no landscape analysed has both; their axes are {', '.join(known)}")
    return names[0], names[1]


def analyze_command(
    landscapes: list[str] = LandscapesArgument,
    phase: int | None = PhaseOption,
    json_output: bool = typer.Option(False, "--json", help="Print every table as one JSON document instead."),
    tables: list[str] | None = TablesOption,
    diagnostics: str = DiagnosticsOption,
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Print the paper's tables for LANDSCAPE… (analysed as far as the storage goes; what is missing is named)."""
    from gcrl_hpo.analysis.report import json_safe

    with user_errors():
        analysis = _run_analysis(landscapes, phase, tables, storage, artifacts, diagnostics)
        if json_output:
            typer.echo(json.dumps(json_safe(analysis.to_dict()), ensure_ascii=False))
            return
        for land in analysis.landscapes:
            target = analysis.targets.get(land.name)
            state = "complete" if land.complete else "incomplete"
            console.print(
                f"[bold]{land.name}[/]: {land.algorithm} on {land.environment}, {land.num_phases} phases, "
                f"{land.design_size} configurations ({state}); T = phase {target if target is not None else '–'}"
            )
            for line in land.missing():
                console.print(f"  [yellow]missing[/]: {line}", highlight=False)
        for note in analysis.notes:
            console.print(f"[dim]note: {note}[/]")
        for table in analysis.tables.values():
            console.print()
            if table.empty:
                console.print(f"[bold]Table {table.number}: {table.title}[/] — no rows")
            else:
                console.print(rich_table(table.display, f"Table {table.number}: {table.title}"))
            if table.summary_display is not None and not table.summary_display.empty:
                console.print(rich_table(table.summary_display, f"Table {table.number} summary"))
            for line in table.inputs:
                console.print(f"[dim]computed from: {line}[/]", highlight=False)
            for line in table.missing:
                console.print(f"[yellow]missing[/]: {line}", highlight=False)
            for line in table.notes:
                console.print(f"[dim]note: {line}[/]", highlight=False)


AxesOption = typer.Option(
    None,
    "--axes",
    help="The two axes of the landscape figure's 2-D slice, e.g. learning_rate,expectile (the other axes are held "
    "at each phase's best configuration). Default: (η, α) for an (η, α) landscape, else the two most important "
    "by fANOVA.",
    show_default=False,
)
CompareOption = typer.Option(
    None,
    "--compare",
    metavar="LANDSCAPE",
    help="Tuning study only: compare its final incumbent with LANDSCAPE's best of the last phase (a landscape in "
    "the same storage, e.g. the grid on the same dataset).",
    show_default=False,
)


def report_command(
    landscapes: list[str] = LandscapesArgument,
    out: Path = typer.Option(..., "--out", "-o", help="Report folder (created); index.md is its entry point."),
    phase: int | None = PhaseOption,
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the PNG and PDF figures."),
    publish: bool = typer.Option(
        True, "--publish/--no-publish", help="Also write the metrics and figures into the studies (optuna-dashboard)."
    ),
    axes: str | None = AxesOption,
    diagnostics: str = DiagnosticsOption,
    compare: str | None = CompareOption,
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Write the tables (Markdown, LaTeX, CSV) and figures (PNG, PDF) for LANDSCAPE… into --out.

    For a tuning study (`gcrl-hpo tune`: its stored spec has a [tuning] table) it writes the tuning report instead:
    the best configuration per phase, the incumbent trajectory against trials, member-steps and seconds, and with
    --compare the comparison with a landscape.

    Example: gcrl-hpo report quickstart --out report"""
    from gcrl_hpo.analysis.report import write_report
    from gcrl_hpo.analysis.tuning import find_tuning_spec

    with user_errors():
        tuning_spec = find_tuning_spec(storage, landscapes)
        if tuning_spec is not None:
            write_tuning_study_report(tuning_spec, out, compare, figures, publish, storage, artifacts)
            return
        if compare is not None:
            from gcrl_hpo.errors import GcrlHpoError

            raise GcrlHpoError(
                f"--compare {compare}: compares a tuning study (`gcrl-hpo tune`) with a landscape; "
                f"{', '.join(landscapes)} is a landscape. Fix: report the tuning study, e.g. "
                f"`gcrl-hpo report <tuning study> --compare {landscapes[0]}`"
            )
        analysis = _run_analysis(landscapes, phase, None, storage, artifacts, diagnostics)
        slice_axes = _slice_axes(axes, analysis)
        report = write_report(
            analysis, out, figures=figures, artifact_store=_artifact_store(artifacts), landscape_axes=slice_axes
        )
        if publish:
            _publish_landscapes(landscapes, out, figures, storage, artifacts)
        _print_landscape_report(analysis, report, out)


def _publish_landscapes(
    landscapes: list[str], out: Path, figures: bool, storage: str | None, artifacts: str | None
) -> None:
    """Write each landscape's metrics into its phase studies and attach its PNG figures of the report in ``out``."""
    from gcrl_hpo.analysis.publish import publish_landscape
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage

    rdb, store = open_storage(storage, create=False), open_artifact_store(artifacts)
    for name in landscapes:
        pngs = sorted(Path(out, "figures").glob(f"*{name}*.png")) if figures else []
        publish_landscape(rdb, store, name, pngs)


def _print_landscape_report(analysis: Any, report: Any, out: Path) -> None:
    """The main table of a written landscape report, what each table was computed from, the files and what is
    missing."""
    main = next(iter(analysis.tables.values()), None)
    if main is not None and not main.empty:
        console.print(rich_table(main.display, f"Table {main.number}: {main.title}"))
    for table in analysis.tables.values():
        for line in table.inputs:
            console.print(f"table {table.number} ({table.key}) computed from: {line}", highlight=False)
    tables = sum(1 for f in report.files if f.parts[0] == "tables")
    drawn = sum(1 for f in report.files if f.parts[0] == "figures")
    console.print(f"report written to {out}: {tables} table files, {drawn} figure files; open {out / 'index.md'}")
    print_missing(analysis.missing + report.missing)
