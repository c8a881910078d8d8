"""``gcrl-hpo export``: the tidy per-member results of landscapes as CSV or Parquet."""

from __future__ import annotations

from pathlib import Path

import typer

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import StorageOption, StoredOnlyArtifactsOption


def export_command(
    landscapes: list[str] = typer.Argument(..., metavar="LANDSCAPE...", help="The landscapes whose results to export."),
    out: Path = typer.Option(..., "--out", "-o", help="The file to write: FILE.csv or FILE.parquet (by its suffix)."),
    diagnostics: str = typer.Option(
        "auto",
        "--diagnostics",
        help="Which diagnostics: auto (recomputed by gcrl-hpo diagnose where present, else the trial-time ones), "
        "trial, or recomputed.",
    ),
    storage: str | None = StorageOption,
    artifacts: str | None = StoredOnlyArtifactsOption,
) -> None:
    """Write one row per (landscape, phase, configuration, seed) of LANDSCAPE… to --out.

    Columns: landscape, agent, extractor, dataset, phase, config_index, seed, learning_rate, awr_temperature,
    success, r_dist, diverged, steps, trial_number, diverged_at, start_step, end_step, train_seconds (the batch's
    wall time, on each of its members), member_train_seconds (a member's share of it: sums to the training time),
    eval_seconds, diagnostics_source, then one column per extra axis of a d-dimensional landscape (by its name), then
    every diagnostic by its name (ESS, Top-5 and saturation empty for a DDPG+BC landscape: they apply only to AWR).
    The same frame in Python: gcrl_hpo.load_results.

    Example: gcrl-hpo export quickstart --out quickstart.csv
    """
    from gcrl_hpo.analysis.diagnostic_sources import DIAGNOSTIC_SOURCES
    from gcrl_hpo.analysis.export import load_results, write_results
    from gcrl_hpo.errors import GcrlHpoError

    with user_errors():
        if diagnostics not in DIAGNOSTIC_SOURCES:
            raise GcrlHpoError(f"--diagnostics {diagnostics!r}: use one of {', '.join(DIAGNOSTIC_SOURCES)}")
        if out.suffix.lower() not in (".csv", ".parquet"):
            raise GcrlHpoError(f"--out {out}: write a .csv or a .parquet file (by its suffix)")
        frame = load_results(storage, landscapes, diagnostics)
        write_results(frame, out)
        phases = frame.groupby("landscape")["phase"].nunique().to_dict() if not frame.empty else {}
        shown = ", ".join(f"{name} ({phases.get(name, 0)} phases)" for name in dict.fromkeys(landscapes))
        console.print(f"{len(frame)} rows × {frame.shape[1]} columns of {shown} written to {out}", highlight=False)
