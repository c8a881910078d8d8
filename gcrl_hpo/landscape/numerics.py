"""Numerics revisions: which computation a stored landscape was trained with, so one landscape never mixes two.

A landscape's identity (:mod:`gcrl_hpo.landscape.execution`) is its spec. But the code that trains a spec can change
what it computes: a fix, or a precision rule moving an op from float32 to bfloat16. Trials trained before and after
such a change must not end up in one landscape. So every stored spec carries ``numerics``, the revision of the code
that wrote it (:data:`NUMERICS`; a stored spec without the field is revision 1). Each revision lists the
change it made and the specs it changes (:data:`CHANGES`). Resuming, joining or extending a landscape whose stored
revision is older is refused when a later change applies to its spec; specs that no change touches resume.
A stored revision newer than this code's is always refused: this code cannot know what it changed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from gcrl_hpo.errors import GcrlHpoError


class TrainedSpec(Protocol):
    """What a numerics change reads of a spec (a :class:`~gcrl_hpo.landscape.spec.LandscapeSpec`)."""

    name: str
    agent: str
    precision: str


class NumericsError(GcrlHpoError):
    """A stored landscape was trained by code whose numbers differ from this code's for its spec."""


@dataclass(frozen=True)
class NumericsChange:
    """What revision ``revision`` changed, when, and which specs (``applies(spec)``) it changed."""

    revision: int
    date: str
    what: str
    applies: Callable[[TrainedSpec], bool]
    last_commit: str  # the last commit of the revision before, for the fix message


#: Every change since revision 1, oldest first.
CHANGES: tuple[NumericsChange, ...] = (
    NumericsChange(
        revision=2,
        date="2026-12-18",
        what="bfloat16 GCIQL runs its critic Q (and the AWR advantage read from it) in bfloat16; before, they were "
        "float32",
        applies=lambda spec: spec.agent == "gciql" and spec.precision == "bfloat16",
        last_commit="88c7386",
    ),
)

#: The revision this code trains (written into every stored spec by ``LandscapeSpec.to_dict``).
NUMERICS = CHANGES[-1].revision if CHANGES else 1


def check_numerics_value(value: Any) -> int:
    """A spec's ``numerics`` field: an integer ≥ 1 (ValueError otherwise)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"must be an integer >= 1 (the numerics revision a stored spec was written with): {value!r}")
    return value


def stored_numerics(stored: Mapping[str, Any]) -> int:
    """The revision a stored spec dict was written with (1 when the dict has no ``numerics``)."""
    return check_numerics_value(stored.get("numerics", 1))


def check_numerics(stored: Mapping[str, Any], spec: TrainedSpec) -> None:
    """Refuse to train ``spec`` into the landscape whose stored spec dict is ``stored`` when the code's numbers for
    it changed since ``stored`` was written (:class:`NumericsError`, naming the change and the fix)."""
    revision = stored_numerics(stored)
    name = spec.name
    if revision > NUMERICS:
        raise NumericsError(
            f"landscape {name!r} was written by a newer gcrl-hpo (numerics revision {revision}; this one has "
            f"{NUMERICS}), which may train it differently. Fix: upgrade gcrl-hpo on this machine"
        )
    changed = [change for change in CHANGES if revision < change.revision and change.applies(spec)]
    if changed:
        listed = "; ".join(f"revision {c.revision} ({c.date}): {c.what}" for c in changed)
        raise NumericsError(
            f"landscape {name!r} was trained by a gcrl-hpo of numerics revision {revision}, and this version "
            f"computes its trials differently ({listed}). Training it here would mix two computations in one "
            f"landscape. Fix: finish it with the gcrl-hpo that created it (commit {changed[0].last_commit} or "
            "earlier), or start it again under another name"
        )
