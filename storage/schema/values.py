"""The structured values of the schema's attributes (:class:`CheckpointRef`, :class:`Lineage`, :class:`BestTrial`)
and the scalar checks and conversions that the attribute writers and the record readers share."""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from gcrl_hpo.storage.schema.errors import SchemaError

__all__ = ["BestTrial", "CheckpointRef", "Lineage", "checkpoint_refs", "float_or_nan", "is_int"]

_T = TypeVar("_T")


def is_int(value: Any) -> bool:
    """Whether ``value`` is an ``int`` and not a ``bool``."""
    return isinstance(value, int) and not isinstance(value, bool)


def float_or_nan(value: Any) -> float:
    """``value`` as a float; ``None`` (a stored ``null``) is NaN."""
    return float("nan") if value is None else float(value)


def _from_fields(
    cls: Callable[..., _T],
    what: str,
    needs: str,
    data: Any,
    convert: Mapping[str, Callable[[Any], Any]],
    optional: Collection[str] = (),
) -> _T:
    """``cls(**{name: convert[name](data[name])})``, in the order of ``convert``; a name in ``optional`` is read with
    ``data.get``. A missing key or a value a converter refuses raises :class:`SchemaError` naming ``what``, ``data`` and
    the keys it ``needs``."""
    try:
        return cls(**{name: fn(data.get(name) if name in optional else data[name]) for name, fn in convert.items()})
    except (KeyError, TypeError, ValueError) as err:
        raise SchemaError(f"{what} {data!r}: needs {needs} ({err})") from None


@dataclass(frozen=True)
class CheckpointRef:
    """One member checkpoint in the artifact store: the seed it belongs to, its artifact id and the bytes' sha256."""

    seed: int
    artifact_id: str
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "artifact_id": self.artifact_id, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CheckpointRef:
        convert = {"seed": int, "artifact_id": str, "sha256": str}
        return _from_fields(cls, "checkpoint reference", "seed, artifact_id and sha256", data, convert)


def checkpoint_refs(value: Any, where: str) -> tuple[CheckpointRef, ...]:
    """A stored ``checkpoints`` list as :class:`CheckpointRef` s (``None``: none); :class:`SchemaError` naming
    ``where`` if it is not a list of ``{seed, artifact_id, sha256}``."""
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise SchemaError(f"{where}: checkpoints must be a list of {{seed, artifact_id, sha256}}, got {value!r}")
    return tuple(v if isinstance(v, CheckpointRef) else CheckpointRef.from_dict(v) for v in value)


def _lineage_checkpoints(value: Any) -> tuple[CheckpointRef, ...]:
    return checkpoint_refs(value, "lineage")


@dataclass(frozen=True)
class Lineage:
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

    def to_dict(self) -> dict[str, Any]:
        return {
            "from_phase": self.from_phase,
            "trial_number": self.trial_number,
            "config_index": self.config_index,
            "checkpoints": [ref.to_dict() for ref in self.checkpoints],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Lineage:
        convert = {"from_phase": int, "trial_number": int, "config_index": int, "checkpoints": _lineage_checkpoints}
        needs = "from_phase, trial_number, config_index"
        return _from_fields(cls, "lineage", needs, data, convert, optional=("checkpoints",))


@dataclass(frozen=True)
class BestTrial:
    """The best trial of a complete phase (highest mean success; ties by mean R_dist, then config index)."""

    trial_number: int
    config_index: int
    value: float
    r_dist: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "trial_number": self.trial_number,
            "config_index": self.config_index,
            "value": self.value,
            "r_dist": self.r_dist,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BestTrial:
        convert = {"trial_number": int, "config_index": int, "value": float, "r_dist": float}
        return _from_fields(cls, "best", "trial_number, config_index, value, r_dist", data, convert)
