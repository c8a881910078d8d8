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
    from gcrl_hpo.analysis.loading import DIAGNOSTIC_SOURCES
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


def report_command(
    landscapes: list[str] = LandscapesArgument,
    out: Path = typer.Option(..., "--out", "-o", help="Report folder (created); index.md is its entry point."),
    phase: int | None = PhaseOption,
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the PNG and PDF figures."),
    publish: bool = typer.Option(
        True, "--publish/--no-publish", help="Also write the metrics and figures into the studies (optuna-dashboard)."
    ),
    axes: str | None = typer.Option(
        None,
        "--axes",
        help="The two axes of the landscape figure's 2-D slice, e.g. learning_rate,expectile (the other axes are held "
        "at each phase's best configuration). Default: (η, α) for an (η, α) landscape, else the two most important "
        "by fANOVA.",
        show_default=False,
    ),
    diagnostics: str = DiagnosticsOption,
    compare: str | None = typer.Option(
        None,
        "--compare",
        metavar="LANDSCAPE",
        help="Tuning study only: compare its final incumbent with LANDSCAPE's best of the last phase (a landscape in "
        "the same storage, e.g. the grid on the same dataset).",
        show_default=False,
    ),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Write the tables (Markdown, LaTeX, CSV) and figures (PNG, PDF) for LANDSCAPE… into --out.

    For a tuning study (`gcrl-hpo tune`: its stored spec has a [tuning] table) it writes the tuning report instead:
    the best configuration per phase, the incumbent trajectory against trials, member-steps and seconds, and with
    --compare the comparison with a landscape."""
    from gcrl_hpo.analysis.report import write_report

    with user_errors():
        tuning_spec = _tuning_spec(landscapes, storage)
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
            from gcrl_hpo.analysis.publish import publish_landscape
            from gcrl_hpo.storage.artifacts import open_artifact_store
            from gcrl_hpo.storage.rdb import open_storage

            rdb, store = open_storage(storage, create=False), open_artifact_store(artifacts)
            for name in landscapes:
                pngs = sorted(Path(out, "figures").glob(f"*{name}*.png")) if figures else []
                publish_landscape(rdb, store, name, pngs)
        main = next(iter(analysis.tables.values()), None)
        if main is not None and not main.empty:
            console.print(_rich(main.display, f"Table {main.number}: {main.title}"))
        for table in analysis.tables.values():
            for line in table.inputs:
                console.print(f"table {table.number} ({table.key}) computed from: {line}", highlight=False)
        tables = sum(1 for f in report.files if f.parts[0] == "tables")
        drawn = sum(1 for f in report.files if f.parts[0] == "figures")
        console.print(f"report written to {out}: {tables} table files, {drawn} figure files; open {out / 'index.md'}")
        missing = analysis.missing + report.missing
        if missing:
            console.print(f"[yellow]{len(missing)} missing item(s)[/] (listed in index.md), e.g.:", highlight=False)
            for line in missing[:5]:
                console.print(f"  - {line}", highlight=False)


# ---------------------------------------------------------------------------------------------------------------------
# The tuning report (`gcrl-hpo report` on a study made by `gcrl-hpo tune`)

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


def _tuning_spec(landscapes: list[str], storage: str | None) -> Any | None:
    """The stored spec of LANDSCAPE if it is a tuning study (a ``tuning`` entry), else ``None``: the landscape
    report (whose own errors name a missing landscape or storage). A tuning study with other names: an error."""
    from gcrl_hpo.errors import GcrlHpoError
    from gcrl_hpo.orchestration.manager import load_landscape_spec
    from gcrl_hpo.storage.rdb import open_storage

    try:
        rdb = open_storage(storage, create=False)
    except GcrlHpoError:
        return None
    tuning = {}
    for name in landscapes:
        try:
            spec = load_landscape_spec(rdb, name)
        except (GcrlHpoError, KeyError, ValueError, TypeError):
            continue
        if spec.tuning is not None:
            tuning[name] = spec
    if not tuning:
        return None
    if len(landscapes) > 1:
        raise GcrlHpoError(
            f"{', '.join(tuning)} is a tuning study (`gcrl-hpo tune`): report it on its own, e.g. "
            f"`gcrl-hpo report {next(iter(tuning))} --out DIR` (compare it with a landscape by --compare LANDSCAPE)"
        )
    return next(iter(tuning.values()))


def _py(value: Any) -> Any:
    """A numpy / pandas scalar as a plain Python value (for JSON)."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            return value.item()
        except (ValueError, AttributeError):
            return value
    return value


def _num(value: Any, digits: int = 3) -> str:
    value = _py(value)
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "–" if value != value else f"{value:.{digits}f}"
    return str(value)


def _param_text(value: Any) -> str:
    value = _py(value)
    if value is None or (isinstance(value, float) and value != value):
        return "–"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def _best_display(best: Any, axes: list[str]) -> Any:
    import pandas as pd

    from gcrl_hpo.analysis.loading import axis_label

    rows = []
    for _, row in best.iterrows():
        rows.append(
            {
                "Phase": str(int(row["phase"])),
                "Steps": f"{int(row['start_step'])}→{int(row['end_step'])}",
                "Configs": str(int(row["configurations"])),
                "Trial": str(int(row["trial_number"])),
                "Config": str(int(row["config_index"])),
                **{axis_label(axis): _param_text(row[axis]) for axis in axes},
                "S̄": _num(row["value"]),
                "σ_seed": _num(row["seed_std"]),
                "R_dist": _num(row["r_dist_mean"]),
                "Seeds": str(int(row["seeds"])),
            }
        )
    return pd.DataFrame(rows)


def _trajectory_display(highlights: Any, axes: list[str]) -> Any:
    import pandas as pd

    from gcrl_hpo.analysis.loading import axis_label

    rows = []
    for _, row in highlights.iterrows():
        rows.append(
            {
                "#": str(int(row["order"])),
                "Trial (phase)": f"{int(row['trial_number'])} ({int(row['phase'])})",
                "S̄ trial": _num(row["value"]),
                "Member-steps": str(int(row["cum_member_steps"])),
                "Seconds": f"{float(row['cum_seconds']):.1f}",
                "Changed": "★" if bool(row["incumbent_changed"]) else "",
                "Incumbent (phase)": f"{int(row['incumbent_trial'])} ({int(row['incumbent_phase'])})",
                "Config": str(int(row["incumbent_config"])),
                **{axis_label(axis): _param_text(row[f"incumbent_{axis}"]) for axis in axes},
                "S̄": _num(row["incumbent_value"]),
                "σ_seed": _num(row["incumbent_seed_std"]),
                "R_dist": _num(row["incumbent_r_dist"]),
            }
        )
    return pd.DataFrame(rows)


def _comparison_display(name: str, comparison: dict[str, Any]) -> Any:
    import pandas as pd

    def params(values: dict[str, Any]) -> str:
        from gcrl_hpo.analysis.loading import axis_label

        return ", ".join(f"{axis_label(k)} = {_param_text(v)}" for k, v in values.items())

    c = comparison
    rows = [
        {
            "Study": c["landscape"],
            "Role": f"landscape, best of phase {c['landscape_phase']}"
            + ("" if c["landscape_phase_complete"] else " (incomplete)"),
            "Trial (phase)": f"{c['landscape_trial']} ({c['landscape_phase']})",
            "S̄": _num(c["landscape_value"]),
            "σ_seed": _num(c["landscape_seed_std"]),
            "R_dist": _num(c["landscape_r_dist"]),
            "Member-steps": str(c["landscape_member_steps"]),
            "Params": params(c["landscape_params"]),
        },
        {
            "Study": name,
            "Role": "tuning study, final incumbent",
            "Trial (phase)": f"{c['tuning_trial']} ({c['tuning_phase']})",
            "S̄": _num(c["tuning_value"]),
            "σ_seed": _num(c["tuning_seed_std"]),
            "R_dist": _num(c["tuning_r_dist"]),
            "Member-steps": str(c["tuning_member_steps"]),
            "Params": params(c["tuning_params"]),
        },
    ]
    return pd.DataFrame(rows)


def _comparison_sentence(comparison: dict[str, Any]) -> str:
    c = comparison
    return (
        f"Tuner's final incumbent {_num(c['tuning_value'])} vs {c['landscape']}'s best {_num(c['landscape_value'])} "
        f"± {_num(c['landscape_seed_std'])} (σ_seed): difference {c['difference']:+.3f}, {c['verdict']} "
        f"(within one seed-std: {'yes' if c['within_one_std'] else 'no'}); member-steps ratio (tuning ÷ landscape, all "
        f"phases) {c['member_steps_ratio']:.3g} ({c['tuning_member_steps']} ÷ {c['landscape_member_steps']})."
    )


def _incumbent_figure(name: str, trajectory: Any) -> Any:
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
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    panels[0].set_ylim(-0.03, 1.03)  # success rates
    panels[0].set_ylabel("mean success (seed mean)")
    panels[0].legend(fontsize=8, loc="lower right")
    figure.suptitle(f"Incumbent trajectory: {name}")
    return figure


def _tuning_index(
    spec: Any,
    phases: Any,
    best_display: Any,
    highlights_display: Any,
    comparison: dict[str, Any] | None,
    comparison_display: Any,
    figure_stem: str | None,
    missing: list[str],
    totals: dict[str, Any],
) -> str:
    from gcrl_hpo.analysis.report import markdown_table

    t = spec.tuning
    lines = [f"# gcrl-hpo tuning report: {spec.name}\n"]
    lines.append(
        f"Tuning study (`gcrl-hpo tune`) of {spec.agent} on {spec.dataset}: sampler {t.sampler}, promotion "
        f"{t.promotion}" + (f" (reduction {t.reduction})" if t.promotion == "halving" else "") + f", {t.trials} "
        f"trials in phase 1, {spec.seeds} seeds, sampler seed {t.sampler_seed}. Generated from the storage alone; "
        "every number is from the COMPLETE trials.\n"
    )
    lines += ["## Phases\n", markdown_table(phases)]
    lines.append(
        f"In all: {totals['trials']} COMPLETE trials, {totals['member_steps']} member-steps, "
        f"{totals['seconds']:.1f} device-seconds of training.\n"
    )
    lines.append("## Missing\n")
    lines.append("".join(f"- {line}\n" for line in missing) if missing else "Nothing: every phase is complete.\n")
    lines += [
        "## Best configuration per phase\n",
        "Highest mean success S̄ of the phase (ties by mean R_dist, then the lowest config index); Configs: the "
        "configurations the phase trained; σ_seed: per-seed standard deviation (ddof = 0).\n",
        markdown_table(best_display),
        "[CSV](tables/best_per_phase.csv) · [Markdown](tables/best_per_phase.md)\n",
        "## Incumbent trajectory\n",
        "The first and last trials in completion order and every change of incumbent (★); member-steps and seconds "
        "are cumulative after the trial. The CSV has every trial.\n",
        markdown_table(highlights_display),
        "[CSV](tables/incumbent_trajectory.csv) · [Markdown](tables/incumbent_trajectory.md)\n",
    ]
    if figure_stem is not None:
        lines.append(
            f"![Incumbent trajectory]({figure_stem}.png)\n\nIncumbent mean success against cumulative member-steps "
            "(left) and training device-seconds (right); dots are the trials of each phase, stars the changes of "
            f"incumbent, dotted lines the phase boundaries. [PDF]({figure_stem}.pdf)\n"
        )
    if comparison is not None:
        lines += [
            f"## Comparison with {comparison['landscape']}\n",
            markdown_table(comparison_display),
            _comparison_sentence(comparison) + "\n",
            "[CSV](tables/landscape_comparison.csv) · [Markdown](tables/landscape_comparison.md)\n",
        ]
    lines += ["## Conventions\n", "".join(f"- {line}\n" for line in TUNING_CONVENTIONS)]
    return "\n".join(lines)


def _tuning_report(
    spec: Any,
    out: Path,
    compare: str | None,
    figures: bool,
    publish: bool,
    storage: str | None,
    artifacts: str | None,
) -> None:
    """Write the tuning report of ``spec``'s study into ``out`` and print its summary."""
    import pandas as pd

    from gcrl_hpo.analysis.loading import axis_label
    from gcrl_hpo.analysis.report import ReportError, json_safe, markdown_table
    from gcrl_hpo.analysis.tuning import (
        best_per_phase,
        compare_with_landscape,
        incumbent_trajectory,
        trajectory_highlights,
        tuning_trials,
    )
    from gcrl_hpo.errors import GcrlHpoError
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import read_landscape

    name = spec.name
    rdb = open_storage(storage, create=False)
    record = read_landscape(rdb, name)
    trials, axes = tuning_trials(rdb, name)
    if trials.empty:
        raise GcrlHpoError(f"tuning study {name!r} has no COMPLETE trial yet: nothing to report (`gcrl-hpo tune`)")
    best = best_per_phase(trials, axes)
    trajectory = incumbent_trajectory(trials, axes)
    highlights = trajectory_highlights(trajectory)
    comparison = None
    if compare is not None:
        if compare == name:
            raise GcrlHpoError(f"--compare {compare}: compare the tuning study with another landscape")
        other, other_axes = tuning_trials(rdb, compare)
        try:
            comparison = {"landscape": compare, **compare_with_landscape(trials, other, axes, other_axes)}
        except ValueError as err:
            raise GcrlHpoError(f"--compare {compare}: {err}") from None

    missing = []
    phase_rows = []
    num_phases = spec.num_phases
    stored = {p.phase: p for p in record.phases}
    for phase in range(1, num_phases + 1):
        done = int((trials["phase"] == phase).sum())
        size = spec.tuning.phase_size(phase)
        p = stored.get(phase)
        state = "not started" if p is None else ("complete" if p.complete else "running")
        phase_rows.append(
            {
                "Phase": str(phase),
                "Steps": "–" if p is None else f"{p.start_step}→{p.end_step}",
                "Trials": f"{done}/{size}",
                "Status": state,
            }
        )
        if state != "complete":
            missing.append(f"phase {phase}: {state}, {done} of {size} configurations COMPLETE")
    if comparison is not None and not comparison["landscape_phase_complete"]:
        missing.append(f"{compare}: its last phase with results (phase {comparison['landscape_phase']}) is incomplete")
    phases = pd.DataFrame(phase_rows)
    totals = {
        "trials": int(len(trajectory)),
        "member_steps": int(trajectory["cum_member_steps"].iloc[-1]),
        "seconds": float(trajectory["cum_seconds"].iloc[-1]),
    }

    best_display = _best_display(best, axes)
    highlights_display = _trajectory_display(highlights, axes)
    comparison_display = _comparison_display(name, comparison) if comparison is not None else None
    written: list[Path] = []
    figure_stem = None
    try:
        tables_dir, figures_dir = out / "tables", out / "figures"
        tables_dir.mkdir(parents=True, exist_ok=True)
        best.to_csv(tables_dir / "best_per_phase.csv", index=False)
        (tables_dir / "best_per_phase.md").write_text(
            f"# Best configuration per phase: {name}\n\n" + markdown_table(best_display), encoding="utf-8"
        )
        trajectory.to_csv(tables_dir / "incumbent_trajectory.csv", index=False)
        (tables_dir / "incumbent_trajectory.md").write_text(
            f"# Incumbent trajectory: {name}\n\nFirst and last rows and every change of incumbent (★).\n\n"
            + markdown_table(highlights_display),
            encoding="utf-8",
        )
        written += [tables_dir / f for f in ("best_per_phase.csv", "best_per_phase.md")]
        written += [tables_dir / f for f in ("incumbent_trajectory.csv", "incumbent_trajectory.md")]
        if comparison is not None:
            flat = {k: v for k, v in comparison.items() if not k.endswith("_params")}
            flat.update({f"landscape_{k}": v for k, v in comparison["landscape_params"].items()})
            flat.update({f"tuning_{k}": v for k, v in comparison["tuning_params"].items()})
            pd.DataFrame([flat]).to_csv(tables_dir / "landscape_comparison.csv", index=False)
            (tables_dir / "landscape_comparison.md").write_text(
                f"# {name} vs {compare}\n\n"
                + markdown_table(comparison_display)
                + "\n"
                + _comparison_sentence(comparison)
                + "\n",
                encoding="utf-8",
            )
            written += [tables_dir / "landscape_comparison.csv", tables_dir / "landscape_comparison.md"]
        if figures:
            figures_dir.mkdir(parents=True, exist_ok=True)
            stem = figures_dir / f"incumbent_{_safe_name(name)}"
            figure = _incumbent_figure(name, trajectory)
            for fmt in ("png", "pdf"):
                figure.savefig(stem.with_suffix(f".{fmt}"), dpi=150)
                written.append(stem.with_suffix(f".{fmt}"))
            figure_stem = stem.relative_to(out).as_posix()
        final = trajectory.iloc[-1]
        document = {
            "name": name,
            "kind": "tuning",
            "tuning": spec.tuning.to_dict(),
            "axes": axes,
            "seed_std_ddof": 0,
            "totals": totals,
            "best_per_phase": [{k: _py(v) for k, v in row.items()} for row in best.to_dict(orient="records")],
            "final_incumbent": {
                k[len("incumbent_") :]: _py(v) for k, v in final.items() if str(k).startswith("incumbent_")
            },
            "comparison": {
                k: (_py(v) if not isinstance(v, dict) else {a: _py(b) for a, b in v.items()})
                for k, v in comparison.items()
            }
            if comparison is not None
            else None,
            "missing": missing,
            "conventions": list(TUNING_CONVENTIONS),
        }
        (out / "tuning.json").write_text(
            json.dumps(json_safe(document), indent=2, ensure_ascii=False, default=str), encoding="utf-8"
        )
        (out / "index.md").write_text(
            _tuning_index(
                spec,
                phases,
                best_display,
                highlights_display,
                comparison,
                comparison_display,
                figure_stem,
                missing,
                totals,
            ),
            encoding="utf-8",
        )
        written += [out / "tuning.json", out / "index.md"]
    except OSError as err:
        raise ReportError(f"cannot write the report into {out}: {err}. Fix: pass a writable --out folder") from None

    if publish:
        from gcrl_hpo.analysis.publish import publish_landscape
        from gcrl_hpo.storage.artifacts import open_artifact_store

        pngs = [path for path in written if path.suffix == ".png"]
        publish_landscape(rdb, open_artifact_store(artifacts), name, pngs)

    console.print(_rich(best_display, f"{name}: best configuration per phase (σ_seed: ddof 0)"))
    labels = ", ".join(f"{axis_label(a)} = {_param_text(final[f'incumbent_{a}'])}" for a in axes)
    console.print(
        f"final incumbent: trial {int(final['incumbent_trial'])} of phase {int(final['incumbent_phase'])} "
        f"(config {int(final['incumbent_config'])}; {labels}): S̄ = {_num(final['incumbent_value'])} ± "
        f"{_num(final['incumbent_seed_std'])}, after {totals['trials']} trials, {totals['member_steps']} member-steps, "
        f"{totals['seconds']:.1f} s; incumbent changed {int(trajectory['incumbent_changed'].sum())} times",
        highlight=False,
    )
    if comparison is not None:
        console.print(_comparison_sentence(comparison), highlight=False)
    console.print(f"tuning report written to {out}: {len(written)} files; open {out / 'index.md'}")
    if missing:
        console.print(f"[yellow]{len(missing)} missing item(s)[/] (listed in index.md), e.g.:", highlight=False)
        for line in missing[:5]:
            console.print(f"  - {line}", highlight=False)


def _safe_name(name: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def diagnose_command(
    landscape: str = typer.Argument(..., metavar="LANDSCAPE", help="The landscape whose checkpoints to diagnose."),
    phases: list[int] | None = typer.Option(
        None, "--phase", min=1, help="Only these phases (repeatable); all phases by default.", show_default=False
    ),
    batches: int | None = typer.Option(
        None, "--batches", min=1, help="Validation batches M_b (default: the spec's, paper 10).", show_default=False
    ),
    batch_size: int | None = typer.Option(
        None, "--batch-size", min=1, help="Anchors per batch B (default: the spec's, paper 256).", show_default=False
    ),
    negatives: int | None = typer.Option(
        None,
        "--negatives",
        min=1,
        help="Random negatives K per anchor with --negative-kind random (default: the spec's K).",
        show_default=False,
    ),
    negative_kind: str = typer.Option(
        "cross",
        "--negative-kind",
        help="'cross' (the paper's): the other anchors' matched goals of the batch, K = B − 1; or 'random' valid "
        "states (K = --negatives).",
    ),
    probe_seed: int = typer.Option(0, "--probe-seed", help="Seed of the validation batches and negatives."),
    geometry_size: int = typer.Option(
        256, "--geometry-size", min=2, help="n of the n × n state–goal cross-product of the score geometry."
    ),
    device: str = typer.Option("cpu", "--device", help="Where the members are evaluated: cpu, cuda, cuda:1, …"),
    members: int = typer.Option(64, "--members", min=1, help="Members evaluated together (bounds the memory)."),
    dataset_dir: Path | None = typer.Option(
        None,
        "--dataset-dir",
        envvar="GCRL_HPO_DATASET_DIR",
        help="Where the dataset lies on this machine.",
        show_default=False,
    ),
    out: Path | None = typer.Option(
        None,
        "--out",
        "-o",
        help="Folder for the score-geometry figure (default reports/<landscape>/diagnose).",
        show_default=False,
    ),
    force: bool = typer.Option(False, "--force", help="Recompute configurations already done with these settings."),
    geometry_only: bool = typer.Option(
        False, "--geometry-only", help="Only compute the score geometry (hexbin); leave the diagnostics as they are."
    ),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
) -> None:
    """Recompute LANDSCAPE's extraction diagnostics from its stored checkpoints and draw the score geometry.

    The results go into the phase studies (attribute diagnostics_recomputed, raw arrays as study artifacts), where
    analyze and report read them in place of the trial-time diagnostics; the hexbin figure goes into --out and into
    the studies' artifacts (optuna-dashboard).
    """
    import time

    from rich.table import Table as Rich

    from gcrl_hpo.analysis.diagnose import DiagnoseSettings, diagnose_landscape, score_geometry_plot
    from gcrl_hpo.analysis.publish import publish_landscape
    from gcrl_hpo.cli.console import rate_progress
    from gcrl_hpo.orchestration.manager import load_landscape_spec
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        rdb, store = open_storage(storage, create=False), open_artifact_store(artifacts)
        settings = DiagnoseSettings.from_spec(
            load_landscape_spec(rdb, landscape),
            num_batches=batches,
            batch_size=batch_size,
            num_negatives=negatives,
            negatives=negative_kind,
            seed=probe_seed,
            geometry_size=geometry_size,
        )
        start = time.perf_counter()
        with rate_progress("members") as progress:
            task = progress.add_task("diagnostics", total=None, rate=0.0, extra="")

            def on_progress(done: int, total: int, label: str) -> None:
                elapsed = max(time.perf_counter() - start, 1e-9)
                progress.update(task, completed=done, total=total, rate=done / elapsed, extra=label)

            summary = diagnose_landscape(
                rdb,
                store,
                landscape,
                settings,
                phases=phases or None,
                device=device,
                dataset_dir=str(dataset_dir) if dataset_dir else None,
                members_per_call=members,
                force=force,
                geometry_only=geometry_only,
                on_progress=on_progress,
            )
        table = Rich(title=f"{landscape}: diagnostics recomputed from checkpoints", title_justify="left")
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
        if summary.geometries:
            folder = out or Path("reports") / landscape / "diagnose"
            folder.mkdir(parents=True, exist_ok=True)
            result = score_geometry_plot(landscape, summary.agent, summary.dataset, summary.geometries)
            if result.figure is not None:
                paths = [folder / f"score_geometry_{landscape}.{ext}" for ext in ("png", "pdf")]
                for path in paths:
                    result.figure.savefig(path, dpi=150)
                publish_landscape(rdb, store, landscape, [paths[0]])
                console.print(f"score geometry drawn to {paths[0]} (and .pdf); attached to the phase studies")
