"""``gcrl-hpo analyze / report``: the paper's tables and figures for one landscape or a suite, from the storage."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import typer
from rich.table import Table as RichTable

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption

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
    landscapes: list[str], phase: int | None, tables: list[str] | None, storage: str | None, artifacts: str | None
) -> Any:
    from gcrl_hpo.analysis.tables import AnalysisOptions, analyze
    from gcrl_hpo.storage.rdb import open_storage

    rdb = open_storage(storage)
    return analyze(
        rdb, landscapes, AnalysisOptions(phase=phase), artifact_store=_artifact_store(artifacts), tables=tables
    )


def _rich(display: Any, title: str) -> RichTable:
    table = RichTable(title=title, title_justify="left")
    text_columns = {"Environment", "Algorithm", "Landscape", "Close pair"}
    for column in display.columns:
        table.add_column(str(column), justify="left" if column in text_columns else "right")
    for _, row in display.iterrows():
        table.add_row(*(str(row[c]) for c in display.columns))
    return table


def analyze_command(
    landscapes: list[str] = LandscapesArgument,
    phase: int | None = PhaseOption,
    json_output: bool = typer.Option(False, "--json", help="Print every table as one JSON document instead."),
    tables: list[str] | None = TablesOption,
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Print the paper's tables for LANDSCAPE… (analysed as far as the storage goes; what is missing is named)."""
    from gcrl_hpo.analysis.report import json_safe

    with user_errors():
        analysis = _run_analysis(landscapes, phase, tables, storage, artifacts)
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
                console.print(_rich(table.display, f"Table {table.number}: {table.title}"))
            if table.summary_display is not None and not table.summary_display.empty:
                console.print(_rich(table.summary_display, f"Table {table.number} summary"))
            for line in table.missing:
                console.print(f"[yellow]missing[/]: {line}", highlight=False)
            for line in table.notes:
                console.print(f"[dim]note: {line}[/]", highlight=False)


def report_command(
    landscapes: list[str] = LandscapesArgument,
    out: Path = typer.Option(..., "--out", "-o", help="Report folder (created); index.md is its entry point."),
    phase: int | None = PhaseOption,
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the PNG and PDF figures."),
    publish: bool = typer.Option(
        True, "--publish/--no-publish", help="Also write the metrics and figures into the studies (optuna-dashboard)."
    ),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Write the tables (Markdown, LaTeX, CSV) and figures (PNG, PDF) for LANDSCAPE… into --out."""
    from gcrl_hpo.analysis.report import write_report

    with user_errors():
        analysis = _run_analysis(landscapes, phase, None, storage, artifacts)
        report = write_report(analysis, out, figures=figures)
        if publish:
            from gcrl_hpo.analysis.publish import publish_landscape
            from gcrl_hpo.storage.artifacts import open_artifact_store
            from gcrl_hpo.storage.rdb import open_storage

            rdb, store = open_storage(storage), open_artifact_store(artifacts)
            for name in landscapes:
                pngs = sorted(Path(out, "figures").glob(f"*{name}*.png")) if figures else []
                publish_landscape(rdb, store, name, pngs)
        main = next(iter(analysis.tables.values()), None)
        if main is not None and not main.empty:
            console.print(_rich(main.display, f"Table {main.number}: {main.title}"))
        tables = sum(1 for f in report.files if f.parts[0] == "tables")
        drawn = sum(1 for f in report.files if f.parts[0] == "figures")
        console.print(f"report written to {out}: {tables} table files, {drawn} figure files; open {out / 'index.md'}")
        missing = analysis.missing + report.missing
        if missing:
            console.print(f"[yellow]{len(missing)} missing item(s)[/] (listed in index.md), e.g.:", highlight=False)
            for line in missing[:5]:
                console.print(f"  - {line}", highlight=False)
