"""``gcrl-hpo delete LANDSCAPE``: remove a landscape's studies and artifacts, after saying what goes."""

from __future__ import annotations

import sys

import typer

from gcrl_hpo.cli.console import console, format_bytes, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption


def delete_command(
    landscape: str = typer.Argument(..., help="The landscape to remove."),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask; remove at once."),
    force: bool = typer.Option(False, "--force", help="Remove it even with RUNNING trials (their workers are dead)."),
) -> None:
    """Remove LANDSCAPE: its phase and calibration studies (every trial) and the artifacts they hold (checkpoints,
    snapshots, diagnostics, curves, figures). Lists what goes and asks first; an artifact another landscape also
    references stays.

    Example: gcrl-hpo delete quickstart --yes"""
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.deletion import delete_landscape, plan_deletion
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        rdb = open_storage(storage, create=False)
        plan = plan_deletion(rdb, landscape, artifacts)
        console.print(
            f"{landscape}: {len(plan.studies)} studies ({', '.join(plan.studies)}), {plan.trials} trials, "
            f"{len(plan.artifacts)} artifacts ({format_bytes(plan.bytes)})",
            highlight=False,
            soft_wrap=True,
        )
        if plan.kept:
            console.print(f"kept: {len(plan.kept)} artifacts another landscape also references", highlight=False)
        if plan.running and not force:
            delete_landscape(rdb, None, plan)  # refused with the reason and the fix
        if not yes:
            if not sys.stdin.isatty():
                raise typer.BadParameter("no terminal to confirm on: pass --yes to remove it", param_hint="--yes")
            typer.confirm(f"Remove landscape {landscape!r} for good?", abort=True)
        freed = delete_landscape(rdb, open_artifact_store(artifacts), plan, force=force)
        console.print(
            f"removed landscape {landscape}: {len(plan.studies)} studies, {len(plan.artifacts)} artifacts, "
            f"{format_bytes(freed)} freed",
            highlight=False,
        )
