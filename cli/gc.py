"""``gcrl-hpo gc LANDSCAPE``: list (and with ``--delete`` remove) the artifacts that nothing references."""

from __future__ import annotations

import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, format_bytes, user_errors
from gcrl_hpo.cli.landscape import ArtifactsOption, StorageOption


def _age(seconds: float) -> str:
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} d"


def gc_command(
    landscape: str = typer.Argument(..., help="The landscape whose storage and artifact store to check."),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    delete: bool = typer.Option(False, "--delete", help="Remove what is listed (default: only list it)."),
    min_age: float = typer.Option(
        3600.0, "--min-age", min=0.0, help="Only objects older than this many seconds (never a live upload)."
    ),
) -> None:
    """List the artifacts nothing references: superseded snapshots and uploads whose record failed (unreferenced),
    objects no study or trial records (unrecorded), and interrupted writes (partial). --delete removes them; a
    referenced artifact is never touched."""
    from gcrl_hpo.storage.artifact_gc import find_orphans, remove_orphans
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import read_landscape

    with user_errors():
        rdb = open_storage(storage, create=False)
        read_landscape(rdb, landscape)  # a clear error for an unknown name
        orphans = find_orphans(rdb, landscape, artifacts, min_age=min_age)
        if not orphans:
            console.print(f"{landscape}: no unreferenced artifacts older than {_age(min_age)}")
            return
        table = Table(title=f"{landscape}: artifacts nothing references (older than {_age(min_age)})")
        for column in ("kind", "artifact id", "size", "age", "recorded on"):
            table.add_column(column, justify="right" if column in ("size", "age") else "left")
        for orphan in orphans:
            table.add_row(
                orphan.kind, orphan.artifact_id, format_bytes(orphan.size), _age(orphan.age_seconds), orphan.where
            )
        total = sum(o.size for o in orphans)
        table.caption = f"{len(orphans)} objects, {format_bytes(total)}"
        console.print(table)
        if any(o.kind == "unrecorded" for o in orphans):
            console.print(
                "unrecorded: no study or trial of this storage records these objects; if another storage shares "
                "this artifact store, they may be its own (do not --delete then)",
                style="yellow",
                soft_wrap=True,
            )
        if not delete:
            console.print("nothing removed (dry run): add --delete to remove them")
            return
        freed = remove_orphans(open_artifact_store(artifacts), orphans)
        console.print(f"removed {len(orphans)} objects, {format_bytes(freed)} freed")
