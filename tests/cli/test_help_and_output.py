"""Every command's help as written (no word eaten by markup, one metavar style), and progress that reads in a log."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console
from typer import _click as click

from gcrl_hpo.cli.app import command
from gcrl_hpo.cli.progress import LandscapeProgress, PlainProgress, rate_progress
from gcrl_hpo.orchestration.events import PhaseStatus, StatusChanged, TrainingProgress, TrialsClaimed

ROOT = command()


def _commands(group: click.Command, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], click.Command]]:
    found = [(path, group)]
    for name, sub in getattr(group, "commands", {}).items():
        found += _commands(sub, (*path, name))
    return found


COMMANDS = _commands(ROOT)


def _help(path: tuple[str, ...], capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "120")
    with pytest.raises(SystemExit) as ended:
        ROOT.main([*path, "--help"], prog_name="gcrl-hpo")
    assert ended.value.code in (0, None)
    return capsys.readouterr().out


def _words_in_brackets(text: str) -> set[str]:
    return set(re.findall(r"\[[A-Za-z_.]+\]", text or ""))


@pytest.mark.parametrize("path", [p for p, _ in COMMANDS], ids=lambda p: " ".join(p) or "gcrl-hpo")
def test_help_keeps_every_bracketed_word_and_one_metavar_style(path, capsys, monkeypatch):
    cmd = dict(COMMANDS)[path]
    output = _help(path, capsys, monkeypatch)
    text = " ".join(output.split())  # undo the wrapping
    written = " ".join([cmd.help or "", *(getattr(p, "help", "") or "" for p in cmd.params)])
    for word in _words_in_brackets(written):
        assert word in text, f"{word} was eaten from the help of {' '.join(path)}"
    assert "<bool>" not in text and "\x1b[" not in output
    for param in cmd.params:
        if param.param_type_name == "argument":
            assert param.metavar == param.metavar.upper() and not param.metavar.endswith("..."), param.metavar
        elif not getattr(param, "is_flag", False):
            assert param.metavar is None or re.fullmatch(r"[A-Z]+", param.metavar), (path, param.name, param.metavar)
    if {"storage"} <= {p.name for p in cmd.params}:
        assert "--artifacts URI" in text, f"{' '.join(path)} takes --storage but not --artifacts"


def test_the_long_running_commands_show_an_example(capsys, monkeypatch):
    for name in ("run", "worker", "submit", "report", "export"):
        assert f"Example: gcrl-hpo {name} " in " ".join(_help((name,), capsys, monkeypatch).split()), name


def _log_console() -> tuple[Console, io.StringIO]:
    buffer = io.StringIO()
    return Console(file=buffer, force_terminal=False, width=80), buffer


def test_without_a_terminal_progress_is_timestamped_lines_with_counts_rate_and_eta():
    out, buffer = _log_console()
    progress = rate_progress("episodes", out)
    assert isinstance(progress, PlainProgress)
    progress.every = 0.0
    with progress:
        task = progress.add_task("generate pointmaze", total=4, rate=0.0, extra="")
        progress.update(task, completed=1, rate=2.0, extra="seed 0")
        progress.update(task, completed=4, rate=2.0, extra="seed 0")
    lines = buffer.getvalue().splitlines()
    stamp = r"\[\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\] "
    assert re.fullmatch(
        stamp + r"generate pointmaze: 1/4 episodes, 2\.0 episodes/s, seed 0, elapsed 0:00, ETA 0:02", lines[0]
    )
    assert re.fullmatch(
        stamp + r"generate pointmaze: 4/4 episodes, 2\.0 episodes/s, seed 0, elapsed 0:00, done", lines[1]
    )
    assert len(lines) == 2 and "\x1b" not in buffer.getvalue()


def test_a_run_in_a_log_prints_a_line_at_each_milestone_and_none_for_unchanged_status():
    out, buffer = _log_console()
    status = PhaseStatus(1, 0, 2, 6, 0, 0, 8, 1234.0, 95.0)
    with LandscapeProgress("demo", out, every=3600) as progress:
        progress.on_event(StatusChanged(status, False))
        progress.on_event(StatusChanged(status, False))  # nothing new: no line
        progress.on_event(TrialsClaimed(1, [0, 1]))
        progress.on_event(TrainingProgress(1, 10, 300, 16))  # within `every`: no line
    lines = [line.split("] ", 1)[1] for line in buffer.getvalue().splitlines()]
    assert lines == [
        "phase 1: 0/8 configs done, 2 running, 6 waiting, 0 failed, 1,234 member-steps/s, ETA 1:35",
        "phase 1: claimed trials [0, 1]",
    ]


def test_a_training_line_gives_the_batch_rate_and_eta_and_says_when_evaluation_starts(monkeypatch):
    out, buffer = _log_console()
    now = [0.0]
    monkeypatch.setattr("gcrl_hpo.cli.progress.time.monotonic", lambda: now[0])
    status = PhaseStatus(1, 0, 0, 8, 0, 0, 8, None, None)
    with LandscapeProgress("demo", out, every=5) as progress:
        progress.on_event(StatusChanged(status, False))
        progress.on_event(TrialsClaimed(1, [0, 1, 2]))  # 3 of the 8 waiting now run here
        progress.on_event(TrainingProgress(1, 100, 600, 6))  # the batch's first progress, at t = 0: no line yet
        now[0] = 10.0
        progress.on_event(TrainingProgress(1, 300, 600, 6))  # 200 steps in 10 s: 20 steps/s × 6 members
        now[0] = 20.0
        progress.on_event(TrainingProgress(1, 600, 600, 6))  # done: 500 steps in 20 s
    lines = [line.split("] ", 1)[1] for line in buffer.getvalue().splitlines()]
    assert lines[2:] == [
        "phase 1: 0/8 configs done, 3 running, 5 waiting, 0 failed, member-steps/s –, ETA –; "
        "training step 300/600 × 6 members, 120 member-steps/s, batch ETA 0:15",
        "phase 1: trained step 600/600 × 6 members in 0:20, 150 member-steps/s; evaluating the 6 members",
    ]
