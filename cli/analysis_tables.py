"""What ``gcrl-hpo analyze`` and ``report`` (a landscape's or a tuning study's) print alike: a display table of the
analysis as a rich table, and the items a written report misses."""

from __future__ import annotations

from typing import Any

from rich.table import Table as RichTable

from gcrl_hpo.cli.console import console


def rich_table(display: Any, title: str) -> RichTable:
    """``display`` (a table's display frame) as a rich table titled ``title``: text columns left, numbers right."""
    table = RichTable(title=title, title_justify="left")
    text_columns = {"Environment", "Algorithm", "Landscape", "Close pair"}
    for column in display.columns:
        table.add_column(str(column), justify="left" if column in text_columns else "right")
    for _, row in display.iterrows():
        table.add_row(*(str(row[c]) for c in display.columns))
    return table


def print_missing(missing: list[str]) -> None:
    """How many items the report misses, and the first five of them."""
    if missing:
        console.print(f"[yellow]{len(missing)} missing item(s)[/] (listed in index.md), e.g.:", highlight=False)
        for line in missing[:5]:
            console.print(f"  - {line}", highlight=False)
