"""One look for every command's help: help text printed as written, and one metavar style.

Help text is plain text (``rich_markup_mode=None`` on every Typer app): Rich markup would swallow the spec's table
names (``[worker]``, ``[tuning]``, ``[phases]``). :func:`uniform_metavars` gives every argument and option that takes
a value one metavar in click's style: an argument its name in capitals (``SPEC``, ``LANDSCAPE``); the options every
command shares a word for what they take (``--storage URL``, ``--artifacts URI``, ``--dataset-dir FOLDER``); any other
option its type (``INTEGER``, ``FLOAT``, ``TEXT``, ``PATH``). Choices keep their list.
"""

from __future__ import annotations

from typing import Any

from typer import _click as click

__all__ = ["uniform_metavars"]

_ARGUMENTS = {"spec_path": "SPEC", "landscapes": "LANDSCAPE", "name": "DATASET", "name_or_path": "DATASET"}
_OPTIONS = {
    "storage": "URL",
    "artifacts": "URI",
    "dataset_dir": "FOLDER",
    "folder": "FOLDER",
    "device": "DEVICE",
    "out": "PATH",
    "expert": "PATH",
    "compare": "LANDSCAPE",
    "host": "HOST",
}
_TYPES = {
    "int": "INTEGER",
    "int range": "INTEGER",
    "float": "FLOAT",
    "float range": "FLOAT",
    "str": "TEXT",
    "path": "PATH",
    "list[int]": "INTEGER",
    "list[str]": "TEXT",
}


def _metavar(param: Any, ctx: click.Context) -> str | None:
    if param.param_type_name == "argument":
        explicit = (param.metavar or "").removesuffix("...")  # the usage line adds "..." to a list itself
        return explicit or _ARGUMENTS.get(param.name, param.name.upper())
    if getattr(param, "is_flag", False) or param.metavar:
        return param.metavar
    if param.name in _OPTIONS:
        return _OPTIONS[param.name]
    return _TYPES.get(param.display_type(ctx).strip("<>"))  # None: a choice shows its values


def uniform_metavars(command: click.Command) -> click.Command:
    """Set the metavar of every parameter of ``command`` and its subcommands (see the module docstring)."""
    ctx = click.Context(command)
    for param in command.params:
        param.metavar = _metavar(param, ctx)
    for sub in getattr(command, "commands", {}).values():
        uniform_metavars(sub)
    return command
