"""The structured values of the schema's attributes (:class:`CheckpointRef`, :class:`Lineage`, :class:`BestTrial`)
and the scalar checks and conversions that the attribute writers and the record readers share.

The structured values are dataclasses that pydantic validates when they are read from the storage and dumps when they
are written (:meth:`from_dict`, :meth:`to_dict`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from pydantic import TypeAdapter, ValidationError

from gcrl_hpo.storage.schema.errors import SchemaError

__all__ = ["BestTrial", "CheckpointRef", "Lineage", "checkpoint_refs", "float_or_nan", "is_int"]

_T = TypeVar("_T")


def is_int(value: Any) -> bool:
    """Whether ``value`` is an ``int`` and not a ``bool``."""
    return isinstance(value, int) and not isinstance(value, bool)


def float_or_nan(value: Any) -> float:
    """``value`` as a float; ``None`` (a stored ``null``) is NaN."""
    return float("nan") if value is None else float(value)


def _adapter(cls: type[_T]) -> TypeAdapter[_T]:
    """Pydantic's validator and serialiser of the dataclass ``cls`` (built once per class)."""
    adapter = _ADAPTERS.get(cls)
    if adapter is None:
        adapter = _ADAPTERS[cls] = TypeAdapter(cls)
    return adapter


_ADAPTERS: dict[type, TypeAdapter] = {}


def _read(cls: type[_T], what: str, needs: str, data: Any) -> _T:
    """``data`` (a stored JSON object) as ``cls``, its fields validated by pydantic; a missing key or a value of the
    wrong type raises :class:`SchemaError` naming ``what``, ``data`` and the keys it ``needs``."""
    try:
        return _adapter(cls).validate_python(data)
    except ValidationError as err:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'value'}: {e['msg']}" for e in err.errors())
        raise SchemaError(f"{what} {data!r}: needs {needs} ({problems})") from None


class _Stored:
    """A value stored as a JSON object: :meth:`to_dict` is pydantic's plain-Python dump of the dataclass."""

    def to_dict(self) -> dict[str, Any]:
        return _adapter(type(self)).dump_python(self)


@dataclass(frozen=True)
class CheckpointRef(_Stored):
    """One member checkpoint in the artifact store: the seed it belongs to, its artifact id and the bytes' sha256."""

    seed: int
    artifact_id: str
    sha256: str

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CheckpointRef:
        return _read(cls, "checkpoint reference", "seed, artifact_id and sha256", data)


def checkpoint_refs(value: Any, where: str) -> tuple[CheckpointRef, ...]:
    """A stored ``checkpoints`` list as :class:`CheckpointRef` s (``None``: none); :class:`SchemaError` naming
    ``where`` if it is not a list of ``{seed, artifact_id, sha256}``."""
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise SchemaError(f"{where}: checkpoints must be a list of {{seed, artifact_id, sha256}}, got {value!r}")
    return tuple(v if isinstance(v, CheckpointRef) else CheckpointRef.from_dict(v) for v in value)


@dataclass(frozen=True)
class Lineage(_Stored):
    """Where phase i > 1 starts: seed s of every configuration continues seed s of trial ``trial_number``
    (configuration ``config_index``) of phase ``from_phase`` = i − 1."""

    from_phase: int
    trial_number: int
    config_index: int
    checkpoints: tuple[CheckpointRef, ...] = ()

    def checkpoint(self, seed: int) -> CheckpointRef:
        """The start checkpoint of ``seed``; :class:`SchemaError` if the lineage has none."""
        for ref in self.checkpoints:
            if ref.seed == seed:
                return ref
        seeds = [ref.seed for ref in self.checkpoints]
        raise SchemaError(
            f"lineage (phase {self.from_phase}, trial {self.trial_number}) has no checkpoint of seed {seed} ({seeds})"
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Lineage:
        if isinstance(data, Mapping) and data.get("checkpoints", ()) is None:  # a stored null: no checkpoints
            data = {**data, "checkpoints": ()}
        return _read(cls, "lineage", "from_phase, trial_number, config_index (and checkpoints)", data)


@dataclass(frozen=True)
class BestTrial(_Stored):
    """The best trial of a complete phase (highest mean success; ties by mean R_dist, then config index)."""

    trial_number: int
    config_index: int
    value: float
    r_dist: float

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BestTrial:
        return _read(cls, "best", "trial_number, config_index, value, r_dist", data)
