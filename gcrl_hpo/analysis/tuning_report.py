"""The files of a tuning study's report (``gcrl-hpo report`` on a study made by ``gcrl-hpo tune``).

:func:`write_tuning_report` writes the report of one :class:`~gcrl_hpo.analysis.tuning.TuningResults` into a folder:

* ``tables/best_per_phase.{csv,md}``, ``tables/incumbent_trajectory.{csv,md}`` (the CSV has every trial, the Markdown
  the first and last trials and every change of incumbent) and, with a compared landscape,
  ``tables/landscape_comparison.{csv,md}``;
* ``figures/incumbent_<name>.{png,pdf}`` (:func:`incumbent_figure`), unless the figures are left out;
* ``tuning.json`` (every number, the spec's ``[tuning]`` table, what is missing and :data:`TUNING_CONVENTIONS`) and
  ``index.md`` (:func:`tuning_index`), the entry point.

The display tables it writes and shows are those of :func:`gcrl_hpo.analysis.tuning_tables.tuning_tables`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.report import ReportError, json_safe
from gcrl_hpo.analysis.report_markdown import markdown_table
from gcrl_hpo.analysis.tuning import TuningResults
from gcrl_hpo.analysis.tuning_tables import TuningTables, comparison_sentence, plain_value, tuning_tables

__all__ = [
    "TUNING_CONVENTIONS",
    "TuningReportFiles",
    "incumbent_figure",
    "tuning_index",
    "write_tuning_report",
]

TUNING_CONVENTIONS = (
    "σ_seed is the population standard deviation of the per-seed success over the seeds (ddof = 0).",
    "Member-steps of a trial = seeds × (end_step − start_step) of its phase; a trial resumed from a mid-phase "
    "snapshot (or a retry copy of one) still counts its phase's full steps, and a promoted configuration counts only "
    "its own phase's steps.",
    "Device-seconds are training wall seconds (train_seconds, evaluation not counted): the trials trained in one "
    "batch share their batch's time, so each batch, identified by (phase, worker, train_seconds[0]), is counted "
    "once, at the completion of its first trial; the batch's other trials add 0 s.",
    "Incumbent: the best (phase, mean success) so far in completion order (datetime_complete): a configuration of a "
    "later phase (trained longer) beats any earlier-phase value; ties by mean success, then mean R_dist; an equal "
    "result keeps the earlier incumbent. PRUNED proposals (duplicate_of, surplus) never trained and never count.",
)


# ---------------------------------------------------------------------------------------------------------------------
# The figure and index.md


def incumbent_figure(name: str, trajectory: pd.DataFrame) -> Any:
    """Incumbent mean success against cumulative member-steps and device-seconds (Agg canvas, no pyplot); the trials
    are dots per phase, the phase boundaries dotted lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(figure)
    panels = figure.subplots(1, 2, sharey=True)
    last_phase = int(trajectory["phase"].max())
    for ax, column, label in zip(
        panels,
        ("cum_member_steps", "cum_seconds"),
        ("member-steps (cumulative)", "device-seconds, training (cumulative, each batch once)"),
        strict=True,
    ):
        for phase, group in trajectory.groupby("phase", sort=True):
            ax.scatter(group[column], group["value"], s=16, alpha=0.55, label=f"phase {int(phase)} trials")
        ax.step(
            trajectory[column], trajectory["incumbent_value"], where="post", color="black", lw=1.8, label="incumbent"
        )
        changed = trajectory[trajectory["incumbent_changed"].astype(bool)]
        ax.scatter(changed[column], changed["incumbent_value"], marker="*", s=70, color="black", zorder=3)
        _phase_boundaries(ax, trajectory, column, last_phase)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    panels[0].set_ylim(-0.03, 1.03)  # success rates
    panels[0].set_ylabel("mean success (seed mean)")
    panels[0].legend(fontsize=8, loc="lower right")
    figure.suptitle(f"Incumbent trajectory: {name}")
    return figure


def _phase_boundaries(ax: Any, trajectory: pd.DataFrame, column: str, last_phase: int) -> None:
    """A dotted line on ``ax`` where each phase before ``last_phase`` ended (its last trial's ``column``), labelled
    with the next phase."""
    for phase in range(1, last_phase):
        ended = trajectory[trajectory["phase"] == phase]
        if ended.empty:
            continue
        x = float(ended[column].max())
        ax.axvline(x, ls=":", color="grey", lw=1)
        ax.annotate(
            f"phase {phase + 1} →",
            (x, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            fontsize=8,
            color="grey",
        )


def _study_paragraph(results: TuningResults) -> str:
    """The first paragraph of ``index.md``: the tuning study's agent, dataset, sampler, promotion, trials and seeds."""
    spec, t = results.spec, results.spec.tuning
    assert t is not None
    return (
        f"Tuning study (`gcrl-hpo tune`) of {spec.agent} on {spec.dataset}: sampler {t.sampler}, promotion "
        f"{t.promotion}" + (f" (reduction {t.reduction})" if t.promotion == "halving" else "") + f", {t.trials} "
        f"trials in phase 1, {spec.seeds} seeds, sampler seed {t.sampler_seed}. Generated from the storage alone; "
        "every number is from the COMPLETE trials.\n"
    )


def tuning_index(results: TuningResults, tables: TuningTables, figure_stem: str | None) -> str:
    """``index.md`` of the report: the study, its phases and totals, what is missing, the tables, the figure
    (``figure_stem``: its path without suffix, relative to the report folder; ``None``: no figure) and the
    conventions."""
    spec, totals, comparison = results.spec, results.totals, results.comparison
    lines = [f"# gcrl-hpo tuning report: {spec.name}\n", _study_paragraph(results)]
    lines += ["## Phases\n", markdown_table(tables.phases)]
    lines.append(
        f"In all: {totals.trials} COMPLETE trials, {totals.member_steps} member-steps, "
        f"{totals.seconds:.1f} device-seconds of training.\n"
    )
    lines.append("## Missing\n")
    missing = results.missing
    lines.append("".join(f"- {line}\n" for line in missing) if missing else "Nothing: every phase is complete.\n")
    lines += [
        "## Best configuration per phase\n",
        "Highest mean success S̄ of the phase (ties by mean R_dist, then the lowest config index); Configs: the "
        "configurations the phase trained; σ_seed: per-seed standard deviation (ddof = 0).\n",
        markdown_table(tables.best),
        "[CSV](tables/best_per_phase.csv) · [Markdown](tables/best_per_phase.md)\n",
        "## Incumbent trajectory\n",
        "The first and last trials in completion order and every change of incumbent (★); member-steps and seconds "
        "are cumulative after the trial. The CSV has every trial.\n",
        markdown_table(tables.trajectory),
        "[CSV](tables/incumbent_trajectory.csv) · [Markdown](tables/incumbent_trajectory.md)\n",
    ]
    if figure_stem is not None:
        lines.append(
            f"![Incumbent trajectory]({figure_stem}.png)\n\nIncumbent mean success against cumulative member-steps "
            "(left) and training device-seconds (right); dots are the trials of each phase, stars the changes of "
            f"incumbent, dotted lines the phase boundaries. [PDF]({figure_stem}.pdf)\n"
        )
    if comparison is not None and tables.comparison is not None:
        lines += [
            f"## Comparison with {comparison['landscape']}\n",
            markdown_table(tables.comparison),
            comparison_sentence(comparison) + "\n",
            "[CSV](tables/landscape_comparison.csv) · [Markdown](tables/landscape_comparison.md)\n",
        ]
    lines += ["## Conventions\n", "".join(f"- {line}\n" for line in TUNING_CONVENTIONS)]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------------------
# Writing the folder


@dataclass
class TuningReportFiles:
    """What :func:`write_tuning_report` wrote: ``files`` in writing order and the display ``tables``."""

    tables: TuningTables
    files: list[Path] = field(default_factory=list)

    @property
    def pngs(self) -> list[Path]:
        """The PNG figures (what the dashboard shows)."""
        return [path for path in self.files if path.suffix == ".png"]


def _write_tables(results: TuningResults, tables: TuningTables, folder: Path) -> list[Path]:
    """The CSV and Markdown tables into ``folder``; returns their paths."""
    name, comparison = results.name, results.comparison
    folder.mkdir(parents=True, exist_ok=True)
    results.best.to_csv(folder / "best_per_phase.csv", index=False)
    (folder / "best_per_phase.md").write_text(
        f"# Best configuration per phase: {name}\n\n" + markdown_table(tables.best), encoding="utf-8"
    )
    results.trajectory.to_csv(folder / "incumbent_trajectory.csv", index=False)
    (folder / "incumbent_trajectory.md").write_text(
        f"# Incumbent trajectory: {name}\n\nFirst and last rows and every change of incumbent (★).\n\n"
        + markdown_table(tables.trajectory),
        encoding="utf-8",
    )
    names = ["best_per_phase.csv", "best_per_phase.md", "incumbent_trajectory.csv", "incumbent_trajectory.md"]
    if comparison is not None and tables.comparison is not None:
        flat = {k: v for k, v in comparison.items() if not k.endswith("_params")}
        flat.update({f"landscape_{k}": v for k, v in comparison["landscape_params"].items()})
        flat.update({f"tuning_{k}": v for k, v in comparison["tuning_params"].items()})
        pd.DataFrame([flat]).to_csv(folder / "landscape_comparison.csv", index=False)
        (folder / "landscape_comparison.md").write_text(
            f"# {name} vs {comparison['landscape']}\n\n"
            + markdown_table(tables.comparison)
            + "\n"
            + comparison_sentence(comparison)
            + "\n",
            encoding="utf-8",
        )
        names += ["landscape_comparison.csv", "landscape_comparison.md"]
    return [folder / n for n in names]


def _tuning_document(results: TuningResults) -> dict[str, Any]:
    """The content of ``tuning.json``."""
    comparison, final = results.comparison, results.trajectory.iloc[-1]
    return {
        "name": results.name,
        "kind": "tuning",
        "tuning": results.spec.tuning.to_dict() if results.spec.tuning is not None else None,
        "axes": results.axes,
        "seed_std_ddof": 0,
        "totals": {
            "trials": results.totals.trials,
            "member_steps": results.totals.member_steps,
            "seconds": results.totals.seconds,
        },
        "best_per_phase": [
            {k: plain_value(v) for k, v in row.items()} for row in results.best.to_dict(orient="records")
        ],
        "final_incumbent": {
            k[len("incumbent_") :]: plain_value(v) for k, v in final.items() if str(k).startswith("incumbent_")
        },
        "comparison": {
            k: (plain_value(v) if not isinstance(v, dict) else {a: plain_value(b) for a, b in v.items()})
            for k, v in comparison.items()
        }
        if comparison is not None
        else None,
        "missing": results.missing,
        "conventions": list(TUNING_CONVENTIONS),
    }


def write_tuning_report(results: TuningResults, out: Path, figures: bool = True) -> TuningReportFiles:
    """Write the report of ``results`` into folder ``out`` (created): the tables, the incumbent figure (PNG and PDF,
    with ``figures``), ``tuning.json`` and ``index.md``. A folder that cannot be written: a :class:`ReportError`."""
    report = TuningReportFiles(tuning_tables(results))
    figure_stem = None
    try:
        report.files += _write_tables(results, report.tables, out / "tables")
        if figures:
            figures_dir = out / "figures"
            figures_dir.mkdir(parents=True, exist_ok=True)
            stem = figures_dir / f"incumbent_{re.sub(r'[^A-Za-z0-9._-]+', '_', results.name)}"
            figure = incumbent_figure(results.name, results.trajectory)
            for fmt in ("png", "pdf"):
                figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
                report.files.append(stem.with_suffix(f".{fmt}"))
            figure_stem = stem.relative_to(out).as_posix()
        (out / "tuning.json").write_text(
            json.dumps(json_safe(_tuning_document(results)), indent=2, ensure_ascii=False, default=str),
            encoding="utf-8",
        )
        (out / "index.md").write_text(tuning_index(results, report.tables, figure_stem), encoding="utf-8")
        report.files += [out / "tuning.json", out / "index.md"]
    except OSError as err:
        raise ReportError(f"cannot write the report into {out}: {err}. Fix: pass a writable --out folder") from None
    return report
