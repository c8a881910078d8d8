"""The tuning study's report for ``gcrl-hpo report``: write it (and attach its figure to the study), then print its
best configuration per phase, final incumbent and comparison."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from gcrl_hpo.cli.analysis_tables import print_missing, rich_table
from gcrl_hpo.cli.console import console

if TYPE_CHECKING:
    from gcrl_hpo.analysis.tuning import TuningResults
    from gcrl_hpo.analysis.tuning_report import TuningReportFiles
    from gcrl_hpo.landscape.spec import LandscapeSpec


def write_tuning_study_report(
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
    from gcrl_hpo.analysis.tuning import tuning_results
    from gcrl_hpo.analysis.tuning_report import write_tuning_report
    from gcrl_hpo.storage.rdb import open_storage

    rdb = open_storage(storage, create=False)
    results = tuning_results(rdb, spec, compare)
    report = write_tuning_report(results, out, figures=figures)
    if publish:
        from gcrl_hpo.analysis.publish import publish_landscape
        from gcrl_hpo.storage.artifacts import open_artifact_store

        publish_landscape(rdb, open_artifact_store(artifacts), results.name, report.pngs)
    _print_tuning_summary(results, report, out)


def _print_tuning_summary(results: TuningResults, report: TuningReportFiles, out: Path) -> None:
    """The best configuration per phase, the final incumbent, the comparison, the files written and what is
    missing."""
    from gcrl_hpo.analysis.labels import axis_label
    from gcrl_hpo.analysis.tuning_tables import comparison_sentence, format_number, format_param

    final, totals = results.final, results.totals
    console.print(rich_table(report.tables.best, f"{results.name}: best configuration per phase (σ_seed: ddof 0)"))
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
    print_missing(results.missing)
