"""``[agent_config]``: AgentConfig fields over the agent's OGBench defaults, checked against AgentConfig's field types,
then through AgentConfig itself (its own rules: widths, ranges, the extractor)."""

from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Mapping
from typing import Any

from gcrl_hpo.agents.config import AgentConfig, default_agent_config
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.landscape.spec.errors import SpecError, check_keys, invalid

__all__ = ["AGENT_FIELDS", "SAMPLING_FIELDS", "apply_overrides", "checked_overrides", "config_rule"]

#: The fields ``[agent_config]`` may set, with their types.
AGENT_FIELDS: dict[str, Any] = typing.get_type_hints(AgentConfig)
#: The fields ``[agent_config.sampling]`` may set: the sampler's discount is always the agent's (AgentConfig sets it).
SAMPLING_FIELDS: dict[str, Any] = {
    k: v for k, v in typing.get_type_hints(GoalSamplingConfig).items() if k != "discount"
}


def config_rule(err: ValueError) -> str:
    """The rule of an AgentConfig refusal ("agent config field <key>=<value> is invalid: must be …" → "must be …")."""
    return re.split(r"(?: is invalid)?: (?=must)", str(err))[-1]


def _typed(name: str, value: Any, kind: Any) -> Any:
    """``value`` checked against the field type ``kind`` and converted to its JSON form (tuples → lists)."""
    is_int = isinstance(value, int) and not isinstance(value, bool)
    if kind is bool:
        if not isinstance(value, bool):
            raise invalid(name, value, "must be true or false")
        return value
    if kind is int:
        if not is_int:
            raise invalid(name, value, "must be an integer")
        return value
    if kind is float:
        if (
            not isinstance(value, (int, float))
            or isinstance(value, bool)
            or value != value
            or abs(value) == float("inf")
        ):
            raise invalid(name, value, "must be a finite number")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise invalid(name, value, "must be a string")
        return value
    if typing.get_origin(kind) is tuple:
        widths_ok = isinstance(value, (list, tuple)) and value
        if not widths_ok or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value):
            raise invalid(name, value, "must be a non-empty list of positive integer layer widths, e.g. [256, 256]")
        return list(value)
    raise invalid(name, value, f"has unsupported type {kind}")  # pragma: no cover - AgentConfig has no other types


def _sampling(value: Any, default: GoalSamplingConfig) -> dict[str, Any]:
    path = "agent_config.sampling"
    allowed = list(SAMPLING_FIELDS)
    if not isinstance(value, Mapping):
        raise invalid(path, value, f"must be a table ([{path}]) with keys {', '.join(allowed)}")
    if "discount" in value:
        raise invalid(
            f"{path}.discount", value["discount"], "not settable: the sampler uses the agent's γ (set discount)"
        )
    check_keys(value, path, allowed)
    out = {key: _typed(f"{path}.{key}", v, SAMPLING_FIELDS[key]) for key, v in value.items()}
    try:
        dataclasses.replace(default, **out)
    except ValueError as err:
        named = [k for k in allowed if f"GoalSamplingConfig.{k}" in str(err)]
        raise SpecError(f"{path}.{named[0]}" if named else path, f"invalid goal sampling: {err}") from None
    return out


def checked_overrides(agent: str, overrides: Any) -> dict[str, Any]:
    """The ``[agent_config]`` table for ``agent``, validated; in JSON form (tuples as lists)."""
    allowed = list(AGENT_FIELDS)
    if not isinstance(overrides, Mapping):
        raise invalid("agent_config", overrides, f"must be a table of AgentConfig fields: {', '.join(allowed)}")
    check_keys(overrides, "agent_config", allowed)
    default = default_agent_config(agent)
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key == "sampling":
            out[key] = _sampling(value, default.sampling)
            continue
        out[key] = _typed(f"agent_config.{key}", value, AGENT_FIELDS[key])
        try:
            apply_overrides(default, {key: out[key]})
        except ValueError as err:
            raise invalid(f"agent_config.{key}", value, config_rule(err)) from None
    try:
        config = apply_overrides(default, out)
    except ValueError as err:
        raise SpecError("agent_config", f"the overrides together are invalid: {err}") from None
    if config.extractor != "awr" and agent == "gcivl":
        raise invalid(
            "agent_config.extractor",
            config.extractor,
            "must be 'awr' for gcivl: it learns no Q function, so DDPG+BC has nothing to climb (use gciql, qrl or crl)",
        )
    return out


def apply_overrides(config: AgentConfig, overrides: Mapping[str, Any]) -> AgentConfig:
    """``config`` with the (validated, JSON-form) overrides applied."""
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in ("actor_hidden", "value_hidden"):
            changes[key] = tuple(value)
        elif key == "sampling":
            changes[key] = dataclasses.replace(config.sampling, **value)
        else:
            changes[key] = value
    return config.replace(**changes)
