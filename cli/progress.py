"""Progress that reads everywhere: Rich's live bars and table on a terminal; plain, timestamped lines in a log.

A log file (SLURM's ``--output``, ``nohup``, CI) is not a terminal: Rich's live display draws only its last frame
there, and its bars come out cut (``━ … 3.7 episodes/s … ETA 0:…``). Without a terminal every progress display here
prints one line per task every :func:`line_seconds` seconds (``$GCRL_HPO_PROGRESS_SECONDS``, default 30) and when the
task ends, each with its time, counts, rate and ETA, and never a control code.

- :func:`rate_progress`: a bar per task (done/total, rate, a text field, elapsed, ETA), or its lines;
- :class:`LandscapeProgress`: ``gcrl-hpo run``'s live status table, or a line at each milestone (a phase opened or
  done, trials claimed, snapshotted, completed, released) and every :func:`line_seconds` while training.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from gcrl_hpo.cli.console import console

__all__ = ["LandscapeProgress", "PlainProgress", "format_eta", "line_seconds", "rate_progress", "stamp"]

PROGRESS_SECONDS_ENV = "GCRL_HPO_PROGRESS_SECONDS"
DEFAULT_LINE_SECONDS = 30.0


def line_seconds() -> float:
    """Seconds between two progress lines of one task in a log (``$GCRL_HPO_PROGRESS_SECONDS``, default 30)."""
    try:
        value = float(os.environ.get(PROGRESS_SECONDS_ENV, "") or DEFAULT_LINE_SECONDS)
    except ValueError:
        return DEFAULT_LINE_SECONDS
    return value if value >= 0 else DEFAULT_LINE_SECONDS


def stamp() -> str:
    """This moment as a log line's prefix: ``[2026-12-20 21:50:01]``."""
    return time.strftime("[%Y-%m-%d %H:%M:%S]")


def format_eta(seconds: float | None) -> str:
    """``h:mm:ss`` (or ``m:ss``); ``–`` when unknown."""
    if seconds is None or seconds != seconds or seconds < 0:
        return "–"
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


@dataclass
class _Task:
    description: str
    total: float | None
    fields: dict[str, Any]
    completed: float = 0.0
    started: float = field(default_factory=time.monotonic)
    printed: float = field(default_factory=time.monotonic)
    ended: bool = False


class PlainProgress:
    """What :func:`rate_progress` gives without a terminal: the same calls as Rich's ``Progress`` (``add_task``,
    ``update``, ``advance``, a ``with`` block), printed as timestamped lines."""

    def __init__(self, unit: str, out: Console, every: float | None = None) -> None:
        self.unit = unit
        self.out = out
        self.every = line_seconds() if every is None else every
        self.tasks: list[_Task] = []

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        for task in self.tasks:
            if not task.ended and task.completed:
                self._print(task)

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        self.tasks.append(_Task(description, total, fields))
        return len(self.tasks) - 1

    def update(
        self, task_id: int, *, completed: float | None = None, total: float | None = None, advance: float = 0.0,
        **fields: Any,
    ) -> None:  # fmt: skip
        task = self.tasks[task_id]
        if total is not None:
            task.total = total
        if completed is not None:
            task.completed = completed
        task.completed += advance
        task.fields.update(fields)
        done = task.total is not None and task.completed >= task.total
        if done and not task.ended:
            task.ended = True
            self._print(task)
        elif not done and time.monotonic() - task.printed >= self.every:
            self._print(task)

    def advance(self, task_id: int, advance: float = 1.0) -> None:
        self.update(task_id, advance=advance)

    def _print(self, task: _Task) -> None:
        task.printed = now = time.monotonic()
        elapsed = now - task.started
        count = f"{task.completed:,.0f}/{task.total:,.0f}" if task.total is not None else f"{task.completed:,.0f}"
        rate = task.fields.get("rate") or (task.completed / elapsed if elapsed > 0 else 0.0)
        left = (task.total - task.completed) / rate if task.total is not None and rate else None
        parts = [f"{task.description}: {count} {self.unit}", f"{rate:,.1f} {self.unit}/s"]
        if task.fields.get("extra"):
            parts.append(str(task.fields["extra"]))
        parts.append(f"elapsed {format_eta(elapsed)}")
        parts.append("done" if task.ended else f"ETA {format_eta(left)}")
        self.out.print(f"{stamp()} " + ", ".join(parts), markup=False, highlight=False, soft_wrap=True)


def rate_progress(unit: str, out: Console | None = None) -> Progress | PlainProgress:
    """A progress display per task: done/total, ``<rate> <unit>/s`` (task field ``rate``), a text field ``extra``,
    elapsed and ETA; bars on a terminal, timestamped lines elsewhere (see the module docstring)."""
    out = console if out is None else out
    if not out.is_terminal:
        return PlainProgress(unit, out)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:.1f} " + unit + "/s"),
        TextColumn("{task.fields[extra]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=out,
        transient=False,
    )


def _status_table(name: str, status: Any, train: Any | None) -> Table:
    table = Table(title=f"landscape {name}")
    for column in ("phase", "configs done", "running", "waiting", "failed", "member-steps/s", "ETA", "training"):
        table.add_column(column, justify="right")
    rate = f"{status.member_steps_per_s:,.0f}" if status.member_steps_per_s else "–"
    training = f"{train.done}/{train.total} steps × {train.members} members" if train is not None else ""
    table.add_row(
        str(status.phase),
        f"{status.configs_done}/{status.design_size}",
        str(status.running),
        str(status.waiting),
        str(status.failed),
        rate,
        format_eta(status.eta_seconds),
        training,
    )
    return table


class LandscapeProgress:
    """``gcrl-hpo run``'s progress from the run's events: on a terminal a live status table; elsewhere a line at each
    milestone and, while a batch trains, every :func:`line_seconds` seconds. Use as ``with ... as progress`` and pass
    ``progress.on_event`` as the run's ``on_event``."""

    def __init__(self, name: str, out: Console | None = None, every: float | None = None) -> None:
        self.name = name
        self.out = console if out is None else out
        self.every = line_seconds() if every is None else every
        self.status: Any = None
        self.train: Any = None
        self._live: Live | None = None
        self._last_line = time.monotonic()
        self._last_key: tuple[Any, ...] | None = None
        self._batch_start: tuple[float, int] | None = None  # (time, steps done) at a batch's first progress event

    @contextmanager
    def _display(self) -> Iterator[None]:
        if not self.out.is_terminal:
            yield
            return
        with Live(console=self.out, refresh_per_second=2, transient=False) as live:
            self._live = live
            try:
                yield
            finally:
                self._live = None

    def __enter__(self) -> LandscapeProgress:
        self._context = self._display()
        self._context.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._context.__exit__(*exc)

    def on_event(self, event: Any) -> None:
        from gcrl_hpo.orchestration.events import (
            SnapshotWritten,
            StatusChanged,
            TrainingProgress,
            TrialsClaimed,
            TrialsCompleted,
            TrialsReleased,
        )

        if isinstance(event, TrainingProgress):
            if self.train is None or event.done < self.train.done:
                self._batch_start = (time.monotonic(), event.done)
            self.train = event
        elif isinstance(event, StatusChanged | TrialsCompleted | TrialsReleased):
            self.train = None
            if isinstance(event, StatusChanged):
                self.status = event.status
        elif isinstance(event, TrialsClaimed) and self.status is not None and self.status.phase == event.phase:
            # The manager's counts are of its last pass; this worker's claim moves trials from waiting to running.
            claimed = min(len(event.trials), self.status.waiting)
            self.status = replace(
                self.status, running=self.status.running + claimed, waiting=self.status.waiting - claimed
            )
        if self._live is not None:
            if self.status is not None:
                self._live.update(_status_table(self.name, self.status, self.train))
            return
        match event:
            case StatusChanged(status=status):
                key = (status.phase, status.configs_done, status.running, status.waiting, status.failed)
                if key != self._last_key or time.monotonic() - self._last_line >= self.every:
                    self._last_key = key
                    self._line(self._status_line())
            case TrialsClaimed():
                self._line(f"phase {event.phase}: claimed trials {event.trials}")
            case SnapshotWritten():
                self._line(f"phase {event.phase}: snapshot of trials {event.trials} at step {event.step:,}")
            case TrialsCompleted():
                self._line(f"phase {event.phase}: completed trials {event.trials}")
            case TrialsReleased():
                self._line(f"phase {event.phase}: released trials {event.trials} ({event.reason})")
            case TrainingProgress(done=done, total=total) if done >= total:
                self._line(f"phase {event.phase}: {self._training_text()}; evaluating the {event.members} members")
            case TrainingProgress() if time.monotonic() - self._last_line >= self.every:
                self._line(self._status_line())

    def _status_line(self) -> str:
        parts = []
        if self.status is not None:
            s = self.status
            rate = f"{s.member_steps_per_s:,.0f} member-steps/s" if s.member_steps_per_s else "member-steps/s –"
            parts.append(
                f"phase {s.phase}: {s.configs_done}/{s.design_size} configs done, {s.running} running, "
                f"{s.waiting} waiting, {s.failed} failed, {rate}, ETA {format_eta(s.eta_seconds)}"
            )
        if self.train is not None:
            parts.append(self._training_text())
        return "; ".join(parts) or f"landscape {self.name}: starting"

    def _training_text(self) -> str:
        """The training batch's step, its measured member-steps/s and its ETA (from this batch's progress events)."""
        t = self.train
        where = f"step {t.done:,}/{t.total:,} × {t.members} members"
        started, first = self._batch_start or (time.monotonic(), t.done)
        seconds, done = time.monotonic() - started, t.done - first
        if seconds <= 0 or done <= 0:
            return f"training {where}"
        rate = done / seconds  # steps/s of this batch since its first progress event
        if t.done >= t.total:
            return f"trained {where} in {format_eta(seconds)}, {rate * t.members:,.0f} member-steps/s"
        eta = format_eta((t.total - t.done) / rate)
        return f"training {where}, {rate * t.members:,.0f} member-steps/s, batch ETA {eta}"

    def _line(self, text: str) -> None:
        self._last_line = time.monotonic()
        self.out.print(f"{stamp()} {text}", markup=False, highlight=False, soft_wrap=True)
