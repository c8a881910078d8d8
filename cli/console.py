"""Rendering shared by the commands: one console (tables fold instead of cutting), user errors without tracebacks."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from gcrl_hpo.errors import GcrlHpoError


class _FoldingConsole(Console):
    """Rich's console, whose tables fold a cell that does not fit instead of cutting it to ``…``: in a log file (80
    columns unless ``COLUMNS`` says otherwise) a dataset name or a header that must be read whole stays whole."""

    def print(self, *objects: Any, **kwargs: Any) -> None:
        for item in objects:
            if isinstance(item, Table):
                fold_table(item)
        super().print(*objects, **kwargs)


def fold_table(table: Table) -> Table:
    """Make every column of ``table`` fold what does not fit (headers included) rather than cut it; return it."""
    for column in table.columns:
        column.overflow = "fold"
    return table


console = _FoldingConsole()
error_console = _FoldingConsole(stderr=True)

USER_ERROR_EXIT_CODE = 2


@contextmanager
def user_errors() -> Iterator[None]:
    """Print a :class:`GcrlHpoError` as one red line on stderr and exit with code 2 (or the error's own
    ``exit_code``: 75 for a storage that stayed unreachable); Ctrl-C exits with 130."""
    try:
        yield
    except GcrlHpoError as exc:
        error_console.print(Text.assemble(("error: ", "bold red"), str(exc)), highlight=False, soft_wrap=True)
        raise typer.Exit(getattr(exc, "exit_code", USER_ERROR_EXIT_CODE)) from None
    except KeyboardInterrupt:
        error_console.print("[yellow]interrupted[/]: nothing half-written was kept")
        raise typer.Exit(130) from None


def format_bytes(n: float) -> str:
    """A size for people: ``512 B``, ``3.4 KiB``, ``1.2 MiB``, ``2.0 GiB``."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"
