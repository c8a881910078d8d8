"""The ``gcrl-hpo`` command: parse, call the library, render with rich. Nothing else lives here."""

from __future__ import annotations

import sys

import typer

from gcrl_hpo import __version__
from gcrl_hpo.cli.analysis import analyze_command, report_command
from gcrl_hpo.cli.data import data_app
from gcrl_hpo.cli.delete import delete_command
from gcrl_hpo.cli.diagnose import diagnose_command
from gcrl_hpo.cli.export import export_command
from gcrl_hpo.cli.gc import gc_command
from gcrl_hpo.cli.landscape import calibrate_command, dashboard, list_command, run, status, worker
from gcrl_hpo.cli.plan import plan_command
from gcrl_hpo.cli.spec import spec_app
from gcrl_hpo.cli.submit import submit_command
from gcrl_hpo.cli.train import train
from gcrl_hpo.cli.tune import tune_command

app = typer.Typer(
    rich_markup_mode=None,
    name="gcrl-hpo",
    help="Trainability landscapes for offline goal-conditioned RL (GCIQL, GCIVL, QRL, CRL) on OGBench datasets.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)
app.add_typer(data_app, name="data")
app.add_typer(spec_app, name="spec")
app.command("train")(train)
app.command("run")(run)
app.command("tune")(tune_command)
app.command("worker")(worker)
app.command("submit")(submit_command)
app.command("status")(status)
app.command("list")(list_command)
app.command("dashboard")(dashboard)
app.command("calibrate")(calibrate_command)
app.command("analyze")(analyze_command)
app.command("report")(report_command)
app.command("diagnose")(diagnose_command)
app.command("export")(export_command)
app.command("gc")(gc_command)
app.command("delete")(delete_command)
app.command("plan")(plan_command)


def _version(value: bool) -> None:
    if not value:
        return
    if "--verbose" in sys.argv[1:]:  # --version is eager: it runs before --verbose is parsed
        import json

        from gcrl_hpo.landscape.provenance import provenance

        typer.echo(json.dumps(provenance(), indent=2))
    else:
        typer.echo(f"gcrl-hpo {__version__}")
    raise typer.Exit()


@app.callback()
def root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version (with --verbose: provenance)."
    ),
    verbose: bool = typer.Option(
        False, "--verbose", help="With --version: the code revision, library versions and machine, as JSON."
    ),
) -> None:
    """Trainability landscapes for offline goal-conditioned RL on OGBench."""
    import optuna  # here rather than at start-up: `gcrl-hpo --help` needs no Optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)


def command() -> typer.core.TyperGroup:
    """The ``gcrl-hpo`` click command, with one metavar style across its commands (:mod:`gcrl_hpo.cli.help_style`)."""
    from gcrl_hpo.cli.help_style import uniform_metavars

    return uniform_metavars(typer.main.get_command(app))


def main() -> None:
    command()(prog_name="gcrl-hpo")
