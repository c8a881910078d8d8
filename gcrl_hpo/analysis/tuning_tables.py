"""The display tables of a tuning study's report: text, one row per phase, trial or study.

:func:`tuning_tables` makes the :class:`TuningTables` of one :class:`~gcrl_hpo.analysis.tuning.TuningResults`:
:func:`phases_table` (each phase's steps, trials and state), :func:`best_table` (the best configuration per phase),
:func:`trajectory_table` (the incumbent trajectory's highlights) and, with a compared landscape,
:func:`comparison_table` (with :func:`comparison_sentence`, the comparison in one sentence). Their numbers are formatted
by :func:`format_number` and :func:`format_param` (:func:`py`: a numpy / pandas scalar as a plain Python value). The
report's files (:mod:`gcrl_hpo.analysis.tuning_report`) and the CLI show them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.labels import axis_label
from gcrl_hpo.analysis.tuning import PhaseProgress, TuningResults

__all__ = [
    "TuningTables",
    "best_table",
    "comparison_sentence",
    "comparison_table",
    "format_number",
    "format_param",
    "phases_table",
    "plain_value",
    "trajectory_table",
    "tuning_tables",
]


def plain_value(value: Any) -> Any:
    """A numpy / pandas scalar as a plain Python value (for JSON)."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            return value.item()
        except (ValueError, AttributeError):
            return value
    return value


def format_number(value: Any, digits: int = 3) -> str:
    """A number of the report: ``digits`` decimals for a float, ``–`` for none or NaN, ``yes``/``no`` for a bool."""
    value = plain_value(value)
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "–" if value != value else f"{value:.{digits}f}"
    return str(value)


def format_param(value: Any) -> str:
    """A hyperparameter value: three significant digits for a float, ``–`` for none or NaN."""
    value = plain_value(value)
    if value is None or (isinstance(value, float) and value != value):
        return "–"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def best_table(best: pd.DataFrame, axes: list[str]) -> pd.DataFrame:
    """The display of :func:`~gcrl_hpo.analysis.tuning_trajectory.best_per_phase`: one text row per phase."""
    rows = []
    for _, row in best.iterrows():
        rows.append(
            {
                "Phase": str(int(row["phase"])),
                "Steps": f"{int(row['start_step'])}→{int(row['end_step'])}",
                "Configs": str(int(row["configurations"])),
                "Trial": str(int(row["trial_number"])),
                "Config": str(int(row["config_index"])),
                **{axis_label(axis): format_param(row[axis]) for axis in axes},
                "S̄": format_number(row["value"]),
                "σ_seed": format_number(row["seed_std"]),
                "R_dist": format_number(row["r_dist_mean"]),
                "Seeds": str(int(row["seeds"])),
            }
        )
    return pd.DataFrame(rows)


def trajectory_table(highlights: pd.DataFrame, axes: list[str]) -> pd.DataFrame:
    """The display of :func:`~gcrl_hpo.analysis.tuning_trajectory.trajectory_highlights`: the trial, the cumulative
    member-steps and seconds, and the incumbent after it (★: it changed)."""
    rows = []
    for _, row in highlights.iterrows():
        rows.append(
            {
                "#": str(int(row["order"])),
                "Trial (phase)": f"{int(row['trial_number'])} ({int(row['phase'])})",
                "S̄ trial": format_number(row["value"]),
                "Member-steps": str(int(row["cum_member_steps"])),
                "Seconds": f"{float(row['cum_seconds']):.1f}",
                "Changed": "★" if bool(row["incumbent_changed"]) else "",
                "Incumbent (phase)": f"{int(row['incumbent_trial'])} ({int(row['incumbent_phase'])})",
                "Config": str(int(row["incumbent_config"])),
                **{axis_label(axis): format_param(row[f"incumbent_{axis}"]) for axis in axes},
                "S̄": format_number(row["incumbent_value"]),
                "σ_seed": format_number(row["incumbent_seed_std"]),
                "R_dist": format_number(row["incumbent_r_dist"]),
            }
        )
    return pd.DataFrame(rows)


def comparison_table(name: str, comparison: dict[str, Any]) -> pd.DataFrame:
    """Two text rows: the landscape's best of its last phase and tuning study ``name``'s final incumbent."""

    def params(values: dict[str, Any]) -> str:
        return ", ".join(f"{axis_label(k)} = {format_param(v)}" for k, v in values.items())

    c = comparison
    rows = [
        {
            "Study": c["landscape"],
            "Role": f"landscape, best of phase {c['landscape_phase']}"
            + ("" if c["landscape_phase_complete"] else " (incomplete)"),
            "Trial (phase)": f"{c['landscape_trial']} ({c['landscape_phase']})",
            "S̄": format_number(c["landscape_value"]),
            "σ_seed": format_number(c["landscape_seed_std"]),
            "R_dist": format_number(c["landscape_r_dist"]),
            "Member-steps": str(c["landscape_member_steps"]),
            "Params": params(c["landscape_params"]),
        },
        {
            "Study": name,
            "Role": "tuning study, final incumbent",
            "Trial (phase)": f"{c['tuning_trial']} ({c['tuning_phase']})",
            "S̄": format_number(c["tuning_value"]),
            "σ_seed": format_number(c["tuning_seed_std"]),
            "R_dist": format_number(c["tuning_r_dist"]),
            "Member-steps": str(c["tuning_member_steps"]),
            "Params": params(c["tuning_params"]),
        },
    ]
    return pd.DataFrame(rows)


def comparison_sentence(comparison: dict[str, Any]) -> str:
    """The comparison in one sentence: the difference, the verdict and the member-steps ratio."""
    c = comparison
    return (
        f"Tuner's final incumbent {format_number(c['tuning_value'])} vs {c['landscape']}'s best "
        f"{format_number(c['landscape_value'])} ± {format_number(c['landscape_seed_std'])} (σ_seed): difference "
        f"{c['difference']:+.3f}, {c['verdict']} (within one seed-std: {'yes' if c['within_one_std'] else 'no'}); "
        f"member-steps ratio (tuning ÷ landscape, all phases) {c['member_steps_ratio']:.3g} "
        f"({c['tuning_member_steps']} ÷ {c['landscape_member_steps']})."
    )


def phases_table(phases: list[PhaseProgress]) -> pd.DataFrame:
    """One text row per phase: its steps, COMPLETE trials of its size, and its state."""
    rows = [
        {
            "Phase": str(p.phase),
            "Steps": "–" if p.steps is None else f"{p.steps[0]}→{p.steps[1]}",
            "Trials": f"{p.done}/{p.size}",
            "Status": p.state,
        }
        for p in phases
    ]
    return pd.DataFrame(rows)


@dataclass
class TuningTables:
    """The display tables of a tuning report (``comparison``: ``None`` without a compared landscape)."""

    phases: pd.DataFrame
    best: pd.DataFrame
    trajectory: pd.DataFrame
    comparison: pd.DataFrame | None


def tuning_tables(results: TuningResults) -> TuningTables:
    """The display tables of ``results``."""
    return TuningTables(
        phases=phases_table(results.phases),
        best=best_table(results.best, results.axes),
        trajectory=trajectory_table(results.highlights, results.axes),
        comparison=comparison_table(results.name, results.comparison) if results.comparison is not None else None,
    )
