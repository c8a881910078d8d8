"""The spec's one error type and the pieces of its messages: every refusal names the field by its dotted path, shows
the value as a TOML file writes it, and says what is allowed (and, for an unknown key, the closest allowed one)."""

from __future__ import annotations

import difflib
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

from gcrl_hpo.errors import GcrlHpoError

__all__ = ["SpecError", "check_keys", "invalid", "show_value", "table", "under", "unknown_key"]


class SpecError(GcrlHpoError, ValueError):
    """A landscape spec is invalid; the message names the field (dotted path), its value and what is allowed.

    Attributes:
        field: the dotted path of the offending field (``search_space.learning_rate.low``), or ``None`` for
            problems with the file as a whole (unreadable, malformed TOML).
        problem: the message without the source prefix.
        source: the spec file the error comes from, if any.
    """

    def __init__(self, field: str | None, problem: str, *, source: str | None = None):
        self.field = field
        self.problem = problem
        self.source = source
        text = problem if field is None else f"{field}: {problem}"
        super().__init__(f"{source}: {text}" if source else text)

    def under(self, prefix: str) -> SpecError:
        """The same error for a field nested under ``prefix`` (``design`` + ``size`` → ``design.size``)."""
        nested = prefix if self.field is None else f"{prefix}.{self.field}"
        return SpecError(nested, self.problem, source=self.source)

    def with_source(self, source: str) -> SpecError:
        return SpecError(self.field, self.problem, source=source)


@contextmanager
def under(prefix: str) -> Iterator[None]:
    """Errors raised inside name their field under ``prefix``."""
    try:
        yield
    except SpecError as err:
        raise err.under(prefix) from None


def show_value(value: Any) -> str:
    """``value`` as a TOML file writes it: ``true``, ``"text"``, ``[1, 2]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        value = list(value)
    return repr(value)


def invalid(name: str, value: Any, allowed: str) -> SpecError:
    """``<name>: <value> is invalid: <allowed>``."""
    return SpecError(name, f"{show_value(value)} is invalid: {allowed}")


def unknown_key(path: str, key: str, allowed: Sequence[str]) -> SpecError:
    """An unknown key of the table ``path``, with the closest allowed key when one is close."""
    close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    where = f"[{path}]" if path else "the top level"
    return SpecError(
        f"{path}.{key}" if path else str(key),
        f"unknown key.{hint} Allowed keys at {where}: {', '.join(allowed)}",
    )


def check_keys(values: Mapping[str, Any], path: str, allowed: Sequence[str]) -> None:
    """Refuse the first key of ``values`` that is not in ``allowed``."""
    for key in values:
        if key not in allowed:
            raise unknown_key(path, key, allowed)


def table(parent: Mapping[str, Any], key: str, path: str, allowed: Sequence[str]) -> dict[str, Any]:
    """``parent[key]`` as a table whose keys are all in ``allowed`` (``{}`` when absent)."""
    full = f"{path}.{key}" if path else key
    value = parent.get(key, {})
    if not isinstance(value, Mapping):
        raise SpecError(
            full, f"{show_value(value)} is invalid: must be a table ([{full}]) with keys {', '.join(allowed)}"
        )
    check_keys(value, full, allowed)
    return dict(value)
