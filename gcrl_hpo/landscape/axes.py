"""The fields a landscape may sweep (``[search_space.<name>]``), and how a design point's values become an AgentConfig.

A landscape's axes are η (``learning_rate``) and α (``awr_temperature``), always present, plus up to six more of the
names in :data:`SEARCHABLE_FIELDS`; an axis with low = high is pinned (every configuration takes that value), and 1 to
:data:`MAX_AXES` axes are swept. Their canonical order is the order of that tuple, whatever the order of the spec's
tables.

* numeric :class:`~gcrl_hpo.agents.config.AgentConfig` fields: ``learning_rate``, ``awr_temperature``, ``batch_size``
  (int), ``w_max``, ``discount``, ``tau``, ``expectile``, ``latent_dim`` (int), ``dual_margin``;
* ``actor_width`` / ``value_width`` (int): the width of every hidden layer of ``actor_hidden`` / ``value_hidden``
  (the depth is the base configuration's);
* ``high_alpha`` / ``low_alpha`` (HIQL only): the AWR temperature of one level, the other keeping α;
* ``sampling.<p>``: a goal-relabelling probability of :class:`~gcrl_hpo.data.goal_sampling.GoalSamplingConfig`. The
  three probabilities of one goal (value or actor) sum to 1, so sweeping one sets it to p and rescales the other two to
  sum 1 − p, keeping their ratio: base (0.2, 0.5, 0.3) with ``sampling.value_p_randomgoal`` = 0.5 gives
  (0.2 · 0.5 / 0.7, 0.5 · 0.5 / 0.7, 0.5). At most one probability of each goal may be an axis, and the other two
  must not both be 0 in the base configuration (there is no ratio to keep).

Batching: members of one batched model may differ in η, α and the :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS`
(:data:`PER_MEMBER_FIELDS`); every other axis (:data:`STRUCTURAL_FIELDS`) must be shared by a batch.
:func:`structure_key` tells which configurations can share one, :func:`member_hyper` gives a member's own values.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from gcrl_hpo.agents.config import AgentConfig
from gcrl_hpo.agents.hyper import MEMBER_HYPER_FIELDS

__all__ = [
    "HIQL_FIELDS",
    "INT_FIELDS",
    "MAX_AXES",
    "PER_MEMBER_FIELDS",
    "SAMPLING_GOALS",
    "SEARCHABLE_FIELDS",
    "SHAPE_FIELDS",
    "STRUCTURAL_FIELDS",
    "apply_point",
    "axis_value",
    "field_type",
    "member_hyper",
    "sampling_partners",
    "structure_key",
]

#: The goals whose three relabelling probabilities sum to 1, each with its three ``sampling.*`` names.
SAMPLING_GOALS: dict[str, tuple[str, str, str]] = {
    goal: (f"sampling.{goal}_p_curgoal", f"sampling.{goal}_p_trajgoal", f"sampling.{goal}_p_randomgoal")
    for goal in ("value", "actor")
}

#: Every name a ``[search_space.<name>]`` table may use, in canonical axis order (η and α first).
SEARCHABLE_FIELDS: tuple[str, ...] = (
    "learning_rate",
    "awr_temperature",
    "batch_size",
    "w_max",
    "discount",
    "tau",
    "expectile",
    "latent_dim",
    "dual_margin",
    "actor_width",
    "value_width",
    *SAMPLING_GOALS["value"],
    *SAMPLING_GOALS["actor"],
    "high_alpha",
    "low_alpha",
)
#: HIQL's own axes: the temperature of one level (the other level keeps α).
HIQL_FIELDS: tuple[str, ...] = ("high_alpha", "low_alpha")
#: The integer-valued axes (their dimensions must be ``type = "int"``); every other axis is a float.
INT_FIELDS: tuple[str, ...] = ("batch_size", "latent_dim", "actor_width", "value_width")
#: Axes that change parameter shapes: a phase's configurations continue one checkpoint, so these need one phase.
SHAPE_FIELDS: tuple[str, ...] = ("actor_width", "value_width", "latent_dim")
#: Axes a member of a batched model may carry its own value of: η, α and MEMBER_HYPER_FIELDS.
PER_MEMBER_FIELDS: tuple[str, ...] = ("learning_rate", "awr_temperature", *MEMBER_HYPER_FIELDS)
#: Axes members of one batch must share (:func:`structure_key` differs).
STRUCTURAL_FIELDS: tuple[str, ...] = tuple(n for n in SEARCHABLE_FIELDS if n not in PER_MEMBER_FIELDS)
#: At most this many axes (η and α included).
MAX_AXES = 8

_WIDTHS = {"actor_width": "actor_hidden", "value_width": "value_hidden"}


def field_type(name: str) -> str:
    """``"int"`` or ``"float"``: the type of a searchable field's values; :class:`ValueError` for an unknown name."""
    if name not in SEARCHABLE_FIELDS:
        raise ValueError(f"{name!r} is not a searchable field (one of {', '.join(SEARCHABLE_FIELDS)})")
    return "int" if name in INT_FIELDS else "float"


def sampling_partners(name: str) -> tuple[str, str]:
    """The other two probabilities of a ``sampling.*`` axis's goal (the ones rescaled when it is swept)."""
    for triple in SAMPLING_GOALS.values():
        if name in triple:
            a, b = (n for n in triple if n != name)
            return a, b
    raise ValueError(f"{name!r} is not a goal-sampling probability (sampling.<value|actor>_p_<cur|traj|random>goal)")


def axis_value(config: AgentConfig, name: str) -> float | int:
    """The value a field has in ``config``: a searchable field (for a width, its first hidden layer's) or a
    ``sampling.<p>`` name."""
    if name in _WIDTHS:
        return getattr(config, _WIDTHS[name])[0]
    if name.startswith("sampling."):
        return getattr(config.sampling, name.removeprefix("sampling."))
    if name in HIQL_FIELDS and getattr(config, name) is None:
        return config.awr_temperature  # the level takes α
    return getattr(config, name)


def _checked(name: str, value: Any) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        raise ValueError(f"{name}={value!r} is invalid: must be a number")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name}={value!r} is invalid: must be finite")
    if name in INT_FIELDS:
        if number != int(number):
            raise ValueError(f"{name}={value!r} is invalid: must be an integer")
        return int(number)
    return number


def apply_point(config: AgentConfig, values: Mapping[str, float | int]) -> AgentConfig:
    """``config`` with the searchable fields of ``values`` set (a design point's values, or a trial's params).

    Widths set every hidden layer of their network (depth kept); a ``sampling.*`` value p rescales the other two
    probabilities of its goal to sum 1 − p, keeping their ratio. Raises :class:`ValueError` naming the field for an
    unknown name, a value of the wrong kind, two probabilities of one goal, or a configuration AgentConfig refuses.
    """
    changes: dict[str, Any] = {}
    sampling: dict[str, float] = {}
    for name, raw in values.items():
        field_type(name)
        value = _checked(name, raw)
        if name in _WIDTHS:
            hidden = _WIDTHS[name]
            if value < 1:
                raise ValueError(f"{name}={value!r} is invalid: must be an integer >= 1 (a layer width)")
            changes[hidden] = (value,) * len(getattr(config, hidden))
        elif name.startswith("sampling."):
            sampling[name] = value
        else:
            changes[name] = value
    new_sampling = config.sampling
    for name, p in sampling.items():
        partners = sampling_partners(name)
        clash = [n for n in partners if n in sampling]
        if clash:
            raise ValueError(f"{name} and {clash[0]}: at most one goal probability of a goal may be set at once")
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{name}={p!r} is invalid: a probability must lie in [0, 1]")
        a, b = (getattr(config.sampling, n.removeprefix("sampling.")) for n in partners)
        rest = a + b
        if rest <= 0.0:
            if p != 1.0:
                raise ValueError(
                    f"{name}={p!r} is invalid: the other two probabilities of its goal ({partners[0]}, {partners[1]}) "
                    "are both 0 in the base configuration, so they cannot be rescaled to sum 1 − p"
                )
            a_new = b_new = 0.0
        else:
            a_new, b_new = a * (1.0 - p) / rest, b * (1.0 - p) / rest
        field = {name: p, partners[0]: a_new, partners[1]: b_new}
        new_sampling = dataclasses.replace(new_sampling, **{k.removeprefix("sampling."): v for k, v in field.items()})
    if new_sampling is not config.sampling:
        changes["sampling"] = new_sampling
    try:
        return config.replace(**changes)
    except ValueError as err:
        raise ValueError(f"{', '.join(values)}: {err}") from None


def _hashable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return tuple((k, _hashable(v)) for k, v in sorted(value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_hashable(v) for v in value)
    return value


def structure_key(config: AgentConfig) -> tuple:
    """A hashable key, equal for two configurations iff they can share one batched model: equal in every field but
    η, α and :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS` (``sampling.discount`` follows ``discount``)."""
    free = set(PER_MEMBER_FIELDS)
    if "discount" in free:
        free.add("sampling.discount")
    data = config.to_dict()
    sampling = {k: v for k, v in data.pop("sampling").items() if f"sampling.{k}" not in free}
    kept = {k: v for k, v in data.items() if k not in free}
    kept["sampling"] = sampling
    return _hashable(kept)


def member_hyper(config: AgentConfig) -> tuple[tuple[str, float], ...]:
    """``((name, value), ...)`` of every :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS` field of ``config``, in
    that tuple's order (not sorted): what a batched member carries besides η and α. HIQL's ``high_alpha`` /
    ``low_alpha`` only where the configuration sets one (``None``: the level takes the member's α)."""
    return tuple(
        (name, float(axis_value(config, name)))
        for name in MEMBER_HYPER_FIELDS
        if name not in HIQL_FIELDS or getattr(config, name) is not None
    )
