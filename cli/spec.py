"""``gcrl-hpo spec``: the landscape spec's file format as a JSON Schema, for TOML editors."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from gcrl_hpo.cli.console import console, user_errors

spec_app = typer.Typer(rich_markup_mode=None, help="The landscape spec's file format.", no_args_is_help=True)


@spec_app.command("schema")
def schema_command(
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Write the schema to this file instead of printing it.", show_default=False
    ),
) -> None:
    """Print the JSON Schema of a landscape spec file (or write it with --out).

    TOML editors check and complete spec files with it: put `#:schema ./landscape.schema.json` as the first line of a
    spec (taplo, Even Better TOML). The repository keeps a copy in studies/landscape.schema.json.

    Example: gcrl-hpo spec schema --out studies/landscape.schema.json
    """
    from gcrl_hpo.landscape.spec import landscape_json_schema

    with user_errors():
        text = json.dumps(landscape_json_schema(), indent=2, ensure_ascii=False) + "\n"
        if out is None:
            typer.echo(text, nl=False)
            return
        out.write_text(text, encoding="utf-8")
        console.print(f"JSON Schema of a landscape spec written to {out}", highlight=False)
