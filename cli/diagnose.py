"""``gcrl-hpo diagnose``: recompute a landscape's extraction diagnostics from its stored checkpoints under a progress
bar, print the per-phase summary and draw the score geometry; the library computes and writes, this renders."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.table import Table as RichTable

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption

if TYPE_CHECKING:
    from gcrl_hpo.analysis.diagnose_report import DiagnoseRequest
    from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings, DiagnoseSummary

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
