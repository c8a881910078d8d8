"""The Markdown rendering of tables: a DataFrame as a GitHub-flavoured pipe table, and a
:class:`~gcrl_hpo.analysis.tables.Table`'s Markdown section (heading, caption, inputs, table, summary, missing items and
notes)."""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from gcrl_hpo.analysis.tables import Table

__all__ = ["markdown_table", "table_markdown"]


def _md_cell(value: Any) -> str:
    text = "" if value is None or (isinstance(value, float) and math.isnan(value)) else str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(display: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown pipe table of ``display`` (text columns left-aligned, the others right-aligned)."""
    if display.empty:
        return "_(no rows)_\n"
    columns = [str(c) for c in display.columns]
    left = {"Environment", "Algorithm", "Landscape", "Close pair"}
    header = "| " + " | ".join(_md_cell(c) for c in columns) + " |"
    rule = "|" + "|".join(":---" if c in left else "---:" for c in columns) + "|"
    lines = [header, rule]
    for _, row in display.iterrows():
        lines.append("| " + " | ".join(_md_cell(row[c]) for c in display.columns) + " |")
    return "\n".join(lines) + "\n"


def table_markdown(table: Table, heading_level: int = 2) -> str:
    """A table's Markdown section: heading, caption, its inputs, the table, its summary, missing items and notes."""
    heading = f"{'#' * heading_level} Table {table.number}: {table.title}\n"
    parts = [heading, f"{table.caption}\n"]
    if table.inputs:
        parts.append("Computed from:\n\n" + "".join(f"- {line}\n" for line in table.inputs))
    parts.append(markdown_table(table.display))
    if table.summary_display is not None and not table.summary_display.empty:
        parts.append("Summary:\n")
        parts.append(markdown_table(table.summary_display))
    if table.missing:
        parts.append("Missing:\n\n" + "".join(f"- {line}\n" for line in table.missing))
    if table.notes:
        parts.append("Notes:\n\n" + "".join(f"- {line}\n" for line in table.notes))
    return "\n".join(parts)
