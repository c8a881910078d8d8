"""Hyperparameters that may differ between the members of one batched model (besides η and α).

A landscape over more axes than (η, α) sweeps other :class:`~gcrl_hpo.agents.config.AgentConfig` fields. Those named
here change no tensor shape, so members with different values still train as one model: each member carries its own
value (:attr:`gcrl_hpo.training.train.Member.hyper`) and the losses, the target update and the goal sampler read it per
member.
Every other field (network widths, batch size, latent size) is structural: members of one batch share it.

Names are ``AgentConfig`` field names; goal-sampling probabilities are ``sampling.<GoalSamplingConfig field>``.

Where they are read: ``expectile`` (GCIQL, GCIVL losses), ``discount`` (GCIQL, GCIVL targets and the sampler's
geometric goal offsets of every agent), ``tau`` (the trainer's target EMA), ``w_max`` (every AWR actor loss),
``dual_margin`` (QRL's dual loss), ``sampling.*`` (the goal sampler), ``high_alpha`` / ``low_alpha`` (HIQL's two AWR
temperatures; NaN, a config's ``None``, is the member's α). A field no member of a batch carries is read as the
config's Python float: one value for the whole batch.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcrl_hpo.agents.config import AgentConfig

#: Scalar fields a member may carry its own value of, in this order.
MEMBER_HYPER_FIELDS: tuple[str, ...] = (
    "expectile",
    "discount",
    "tau",
    "w_max",
    "dual_margin",
    "sampling.value_p_curgoal",
    "sampling.value_p_trajgoal",
    "sampling.value_p_randomgoal",
    "sampling.actor_p_curgoal",
    "sampling.actor_p_trajgoal",
    "sampling.actor_p_randomgoal",
    "high_alpha",
    "low_alpha",
)
#: Member fields whose config value may be ``None`` ("the member's α"): :func:`config_value` reads it as NaN.
_ALPHA_LEVELS = ("high_alpha", "low_alpha")

#: The prefix of goal-sampling fields.
SAMPLING_PREFIX = "sampling."
#: The fields the goal sampler reads per member (the six probabilities, and γ for its geometric offsets).
SAMPLER_HYPER_FIELDS: tuple[str, ...] = tuple(
    name for name in MEMBER_HYPER_FIELDS if name.startswith(SAMPLING_PREFIX) or name == "discount"
)

Hyper = tuple[tuple[str, float], ...]


def normalise_hyper(hyper: Mapping[str, Any] | Iterable[tuple[str, Any]] | None) -> Hyper:
    """``hyper`` as ``((name, float value), …)`` in :data:`MEMBER_HYPER_FIELDS` order.

    Accepts a mapping or an iterable of (name, value) pairs (lists from JSON included). Raises ``ValueError`` for
    names outside :data:`MEMBER_HYPER_FIELDS` (naming them), a name given twice or a value that is not a real number.
    """
    if hyper is None:
        return ()
    items = list(hyper.items()) if isinstance(hyper, Mapping) else [tuple(pair) for pair in hyper]
    for pair in items:
        if len(pair) != 2:
            raise ValueError(f"member hyper entry {pair!r}: must be a (name, value) pair")
    names = [str(name) for name, _ in items]
    unknown = sorted({name for name in names if name not in MEMBER_HYPER_FIELDS})
    if unknown:
        raise ValueError(
            f"unknown member hyperparameter(s) {unknown}: a member may carry only {', '.join(MEMBER_HYPER_FIELDS)}"
        )
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"member hyperparameter(s) {repeated} given more than once")
    values: dict[str, float] = {}
    for name, value in items:
        try:
            if isinstance(value, (bool, str, bytes)):
                raise TypeError
            values[str(name)] = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"member hyperparameter {name} = {value!r}: must be a real number") from None
    return tuple((name, values[name]) for name in MEMBER_HYPER_FIELDS if name in values)


def config_value(config: AgentConfig, name: str) -> float:
    """The value of member hyperparameter ``name`` in ``config`` (``sampling.x`` reads ``config.sampling.x``)."""
    if name not in MEMBER_HYPER_FIELDS:
        raise ValueError(f"unknown member hyperparameter {name!r}: expected one of {', '.join(MEMBER_HYPER_FIELDS)}")
    if name.startswith(SAMPLING_PREFIX):
        return float(getattr(config.sampling, name[len(SAMPLING_PREFIX) :]))
    value = getattr(config, name)
    if value is None and name in _ALPHA_LEVELS:
        return math.nan  # the member's own α
    return float(value)


def member_config(config: AgentConfig, hyper: Mapping[str, Any] | Iterable[tuple[str, Any]] | None) -> AgentConfig:
    """``config`` with a member's values applied (validated by :class:`AgentConfig` and its ``GoalSamplingConfig``:
    a value out of range, or goal probabilities that no longer sum to 1, raise ``ValueError``)."""
    pairs = normalise_hyper(hyper)
    if not pairs:
        return config
    top = {name: value for name, value in pairs if not name.startswith(SAMPLING_PREFIX)}
    sampling = {name[len(SAMPLING_PREFIX) :]: value for name, value in pairs if name.startswith(SAMPLING_PREFIX)}
    if "discount" in top:
        sampling["discount"] = top["discount"]
    try:
        return config.replace(**top, sampling=dataclasses.replace(config.sampling, **sampling))
    except ValueError as exc:
        raise ValueError(f"member hyperparameters {dict(pairs)}: {exc}") from exc


__all__ = [
    "MEMBER_HYPER_FIELDS",
    "SAMPLING_PREFIX",
    "Hyper",
    "SAMPLER_HYPER_FIELDS",
    "config_value",
    "member_config",
    "normalise_hyper",
]
