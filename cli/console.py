"""Rendering shared by the commands: one console, user errors without tracebacks, progress bars."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.text import Text

from gcrl_hpo.errors import GcrlHpoError

console = Console()
error_console = Console(stderr=True)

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


def rate_progress(unit: str) -> Progress:
    """A progress bar: done/total, ``<rate> <unit>/s`` (task field ``rate``), a text field ``extra``, elapsed, ETA."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:.1f} " + unit + "/s"),
        TextColumn("{task.fields[extra]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )
