"""``gcrl-hpo analyze / report / diagnose``: the paper's tables and figures for one landscape or a suite, a tuning
study's report, and the diagnostics recomputed from stored checkpoints; the library computes and writes, this
renders."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.table import Table as RichTable

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption

if TYPE_CHECKING:
    from gcrl_hpo.analysis.diagnose_report import DiagnoseRequest
    from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings, DiagnoseSummary
    from gcrl_hpo.landscape.spec import LandscapeSpec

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
                console.print(_rich(table.display, f"Table {table.number}: {table.title}"))
            if table.summary_display is not None and not table.summary_display.empty:
                console.print(_rich(table.summary_display, f"Table {table.number} summary"))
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
            _tuning_report(tuning_spec, out, compare, figures, publish, storage, artifacts)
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
        console.print(_rich(main.display, f"Table {main.number}: {main.title}"))
    for table in analysis.tables.values():
        for line in table.inputs:
            console.print(f"table {table.number} ({table.key}) computed from: {line}", highlight=False)
    tables = sum(1 for f in report.files if f.parts[0] == "tables")
    drawn = sum(1 for f in report.files if f.parts[0] == "figures")
    console.print(f"report written to {out}: {tables} table files, {drawn} figure files; open {out / 'index.md'}")
    _print_missing(analysis.missing + report.missing)


def _print_missing(missing: list[str]) -> None:
    """How many items the report misses, and the first five of them."""
    if missing:
        console.print(f"[yellow]{len(missing)} missing item(s)[/] (listed in index.md), e.g.:", highlight=False)
        for line in missing[:5]:
            console.print(f"  - {line}", highlight=False)


def _tuning_report(
    spec: LandscapeSpec,
    out: Path,
    compare: str | None,
    figures: bool,
    publish: bool,
    storage: str | None,
    artifacts: str | None,
) -> None:
    """Write the tuning report of ``spec``'s study into ``out`` (with ``compare``: a landscape to compare it with),
    attach its figure to the study with ``publish``, and print its summary."""
    from gcrl_hpo.analysis.labels import axis_label
    from gcrl_hpo.analysis.tuning import tuning_results
    from gcrl_hpo.analysis.tuning_report import comparison_sentence, format_number, format_param, write_tuning_report
    from gcrl_hpo.storage.rdb import open_storage

    rdb = open_storage(storage, create=False)
    results = tuning_results(rdb, spec, compare)
    report = write_tuning_report(results, out, figures=figures)
    if publish:
        from gcrl_hpo.analysis.publish import publish_landscape
        from gcrl_hpo.storage.artifacts import open_artifact_store

        publish_landscape(rdb, open_artifact_store(artifacts), results.name, report.pngs)
    final, totals = results.final, results.totals
    console.print(_rich(report.tables.best, f"{results.name}: best configuration per phase (σ_seed: ddof 0)"))
    labels = ", ".join(f"{axis_label(axis)} = {format_param(value)}" for axis, value in final.params.items())
    console.print(
        f"final incumbent: trial {final.trial} of phase {final.phase} (config {final.config}; {labels}): "
        f"S̄ = {format_number(final.value)} ± {format_number(final.seed_std)}, after {totals.trials} trials, "
        f"{totals.member_steps} member-steps, {totals.seconds:.1f} s; "
        f"incumbent changed {results.incumbent_changes} times",
        highlight=False,
    )
    if results.comparison is not None:
        console.print(comparison_sentence(results.comparison), highlight=False)
    console.print(f"tuning report written to {out}: {len(report.files)} files; open {out / 'index.md'}")
    _print_missing(results.missing)


# ---------------------------------------------------------------------------------------------------------------------
# gcrl-hpo diagnose

DiagnosePhasesOption = typer.Option(
    None, "--phase", min=1, help="Only these phases (repeatable); all phases by default.", show_default=False
)
BatchesOption = typer.Option(
    None, "--batches", min=1, help="Validation batches M_b (default: the spec's, paper 10).", show_default=False
)
BatchSizeOption = typer.Option(
    None, "--batch-size", min=1, help="Anchors per batch B (default: the spec's, paper 256).", show_default=False
)
NegativesOption = typer.Option(
    None,
    "--negatives",
    min=1,
    help="Random negatives K per anchor with --negative-kind random (default: the spec's K).",
    show_default=False,
)
NegativeKindOption = typer.Option(
    "cross",
    "--negative-kind",
    help="'cross' (the paper's): the other anchors' matched goals of the batch, K = B − 1; or 'random' valid "
    "states (K = --negatives).",
)
GeometrySizeOption = typer.Option(
    256, "--geometry-size", min=2, help="n of the n × n state–goal cross-product of the score geometry."
)
DatasetDirOption = typer.Option(
    None,
    "--dataset-dir",
    envvar="GCRL_HPO_DATASET_DIR",
    help="Where the dataset lies on this machine.",
    show_default=False,
)
DiagnoseOutOption = typer.Option(
    None,
    "--out",
    "-o",
    help="Folder for the score-geometry figure (default reports/<landscape>/diagnose).",
    show_default=False,
)
GeometryOnlyOption = typer.Option(
    False, "--geometry-only", help="Only compute the score geometry (hexbin); leave the diagnostics as they are."
)


def diagnose_command(
    landscape: str = typer.Argument(..., metavar="LANDSCAPE", help="The landscape whose checkpoints to diagnose."),
    phases: list[int] | None = DiagnosePhasesOption,
    batches: int | None = BatchesOption,
    batch_size: int | None = BatchSizeOption,
    negatives: int | None = NegativesOption,
    negative_kind: str = NegativeKindOption,
    probe_seed: int = typer.Option(0, "--probe-seed", help="Seed of the validation batches and negatives."),
    geometry_size: int = GeometrySizeOption,
    device: str = typer.Option("cpu", "--device", help="Where the members are evaluated: cpu, cuda, cuda:1, …"),
    members: int = typer.Option(64, "--members", min=1, help="Members evaluated together (bounds the memory)."),
    dataset_dir: Path | None = DatasetDirOption,
    out: Path | None = DiagnoseOutOption,
    force: bool = typer.Option(False, "--force", help="Recompute configurations already done with these settings."),
    geometry_only: bool = GeometryOnlyOption,
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Recompute LANDSCAPE's extraction diagnostics from its stored checkpoints and draw the score geometry.

    The results go into the phase studies (attribute diagnostics_recomputed, raw arrays as study artifacts), where
    analyze and report read them in place of the trial-time diagnostics; the hexbin figure goes into --out and into
    the studies' artifacts (optuna-dashboard).
    """
    from gcrl_hpo.analysis.diagnose_report import (
        DiagnoseRequest,
        default_diagnose_folder,
        diagnose_settings,
        draw_score_geometry,
    )
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        rdb, store = open_storage(storage, create=False), open_artifact_store(artifacts)
        request = DiagnoseRequest(
            landscape,
            phases=phases,
            num_batches=batches,
            batch_size=batch_size,
            num_negatives=negatives,
            negatives=negative_kind,
            seed=probe_seed,
            geometry_size=geometry_size,
            device=device,
            dataset_dir=str(dataset_dir) if dataset_dir else None,
            members_per_call=members,
            force=force,
            geometry_only=geometry_only,
        )
        settings = diagnose_settings(rdb, request)
        summary = _diagnose_with_progress(rdb, store, request, settings)
        _print_diagnose_summary(summary)
        drawn = draw_score_geometry(rdb, store, summary, out or default_diagnose_folder(landscape))
        if drawn is not None:
            console.print(f"score geometry drawn to {drawn.png} (and .pdf); attached to the phase studies")


def _diagnose_with_progress(
    rdb: Any, store: Any, request: DiagnoseRequest, settings: DiagnoseSettings
) -> DiagnoseSummary:
    """:func:`~gcrl_hpo.analysis.diagnose_report.run_diagnose` under a progress bar of the members diagnosed."""
    import time

    from gcrl_hpo.analysis.diagnose_report import run_diagnose
    from gcrl_hpo.cli.progress import rate_progress

    start = time.perf_counter()
    with rate_progress("members") as progress:
        task = progress.add_task("diagnostics", total=None, rate=0.0, extra="")

        def on_progress(done: int, total: int, label: str) -> None:
            elapsed = max(time.perf_counter() - start, 1e-9)
            progress.update(task, completed=done, total=total, rate=done / elapsed, extra=label)

        return run_diagnose(rdb, store, request, settings, on_progress)


def _print_diagnose_summary(summary: DiagnoseSummary) -> None:
    """The per-phase table of a diagnose run, its probe, and the first skipped configurations of each phase."""
    table = RichTable(title=f"{summary.landscape}: diagnostics recomputed from checkpoints", title_justify="left")
    for column in ("phase", "recomputed", "kept", "skipped", "score vs distance r", "seconds"):
        table.add_column(column, justify="right")
    for phase in summary.phases:
        geometry = phase.geometry or {}
        r = geometry.get("pearson_r")
        table.add_row(
            str(phase.phase),
            str(phase.recomputed),
            str(phase.reused),
            str(len(phase.skipped)),
            f"{r:.2f} (config {geometry['config_index']})" if r is not None else "–",
            f"{phase.seconds:.1f}",
        )
    console.print(table)
    s = summary.settings
    console.print(
        f"probe: {s['num_batches']} × {s['batch_size']} anchors, K = {s['num_negatives']} {s['negatives']} "
        f"negatives, seed {s['seed']}, w_max {s['w_max']:g}",
        highlight=False,
    )
    for phase in summary.phases:
        for index, why in sorted(phase.skipped.items())[:3]:
            console.print(f"[yellow]skipped[/] phase {phase.phase} config {index}: {why}", highlight=False)
        if len(phase.skipped) > 3:
            console.print(f"[yellow]skipped[/] phase {phase.phase}: {len(phase.skipped) - 3} more", highlight=False)
