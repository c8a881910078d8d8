"""How a spec section is declared: a frozen pydantic dataclass whose fields carry their type, their constraints and
the rule a refusal quotes, validated by pydantic on construction; a refusal is a :class:`SpecError`, never pydantic's
``ValidationError``.

Each field is ``Annotated[<type>, rule("must be …"), <pydantic constraints>]``: pydantic checks the type and the
constraints (strictly: no ``"5"`` for 5, no ``1`` for ``true``, no ``64.0`` for 64), and a failure reads
``<field>: <value> is invalid: <rule>``. Rules across fields (a power of two, ``low < high``, …) live in each
section's ``__post_init__`` and raise :class:`SpecError` themselves. ``execution()`` marks a field that is each
machine's own choice rather than part of the landscape's identity (:mod:`gcrl_hpo.landscape.execution`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

from pydantic import ConfigDict, Field, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass as pydantic_dataclass

from gcrl_hpo.landscape.spec.errors import SpecError, invalid

__all__ = [
    "FiniteFloat",
    "StrictBool",
    "StrictInt",
    "StrictStr",
    "dump",
    "execution",
    "field_rule",
    "is_execution",
    "json_name",
    "rule",
    "spec_section",
]

#: An integer, never a bool or a float.
StrictInt = Annotated[int, Strict()]
#: ``true`` or ``false``, never 0/1 or a string.
StrictBool = Annotated[bool, Strict()]
#: A string.
StrictStr = Annotated[str, Strict()]
#: A finite real number (an integer is accepted).
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]

_CONFIG = ConfigDict(extra="forbid", arbitrary_types_allowed=False)
_RULE = "gcrl_hpo_rule"
_EXECUTION = "gcrl_hpo_execution"
_JSON_NAME = "gcrl_hpo_json_name"

T = TypeVar("T")


def rule(text: str, *, key: str | None = None, **constraints: Any) -> Any:
    """A field's rule (what a refusal says is allowed, also its JSON Schema description) and its pydantic
    constraints (``ge=1``, ``pattern=…``); ``key``: the spec file's key when it is not the field's name."""
    extra: dict[str, Any] = {_RULE: text}
    if key is not None:
        extra[_JSON_NAME] = key
    return Field(description=text, json_schema_extra=extra, **constraints)


def execution(text: str, **constraints: Any) -> Any:
    """:func:`rule` for a field that is an execution setting (never part of the identity)."""
    return Field(description=text, json_schema_extra={_RULE: text, _EXECUTION: True}, **constraints)


def _extra(cls: type, name: str) -> dict[str, Any]:
    info = cls.__pydantic_fields__.get(name)
    extra = getattr(info, "json_schema_extra", None) if info is not None else None
    return extra if isinstance(extra, dict) else {}


def field_rule(cls: type, name: str) -> str:
    """The rule of field ``name`` of section ``cls`` (``"is invalid"`` when it declares none)."""
    return _extra(cls, name).get(_RULE, "is not a valid value")


def is_execution(cls: type, name: str) -> bool:
    """Whether field ``name`` of section ``cls`` is an execution setting."""
    return bool(_extra(cls, name).get(_EXECUTION))


def json_name(cls: type, name: str) -> str:
    """The key a spec file uses for field ``name`` (the field's name unless it declares another)."""
    return _extra(cls, name).get(_JSON_NAME, name)


def _refusal(cls: type, err: ValidationError, given: dict[str, Any]) -> SpecError:
    """The first problem of ``err`` (raised validating ``cls`` from ``given``) as a :class:`SpecError`."""
    first = err.errors(include_url=False)[0]
    loc = [str(part) for part in first["loc"]]
    cause = (first.get("ctx") or {}).get("error")
    if isinstance(cause, SpecError):  # a rule of the section's own __post_init__ (or of a nested section)
        return cause.under(".".join(loc)) if loc else cause
    if not loc:
        return SpecError(None, first["msg"])
    name = loc[0]
    if first["type"] == "unexpected_keyword_argument":
        return SpecError(name, "unknown field")
    value = given.get(name, first.get("input"))
    return invalid(json_name(cls, name), value, field_rule(cls, name))


def spec_section(cls: type[T] | None = None, **options: Any) -> Any:
    """Declare a spec section: a frozen pydantic dataclass (``options`` go to the dataclass, e.g. ``kw_only``) whose
    refusals are :class:`SpecError`."""

    def build(target: type[T]) -> type[T]:
        section = pydantic_dataclass(frozen=True, config=_CONFIG, **options)(target)
        names = [f.name for f in dataclasses.fields(section)]
        init: Callable[..., None] = section.__init__

        @functools.wraps(init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            try:
                init(self, *args, **kwargs)
            except ValidationError as err:
                raise _refusal(section, err, {**dict(zip(names, args, strict=False)), **kwargs}) from None

        section.__init__ = __init__
        return section

    return build if cls is None else build(cls)


@functools.cache
def _adapter(cls: type) -> TypeAdapter:
    return TypeAdapter(cls)


def dump(section: Any, omit_defaults: tuple[str, ...] = ()) -> dict[str, Any]:
    """``section`` as JSON-able data (pydantic's serialisation: tuples become lists), leaving out the fields of
    ``omit_defaults`` that hold their default."""
    data = _adapter(type(section)).dump_python(section, mode="json")
    for f in dataclasses.fields(section):
        if f.name in omit_defaults and getattr(section, f.name) == f.default:
            data.pop(f.name, None)
    return data
