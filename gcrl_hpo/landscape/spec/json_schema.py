"""The spec file's format as a JSON Schema (draft 2020-12), for TOML editors (taplo, Even Better TOML) to complete and
check spec files: pydantic's schemas of the sections, arranged as a file lays them out (``[search_space.<axis>]``
tables, ``[agent_config]`` as AgentConfig's fields, ``numerics``)."""

from __future__ import annotations

import copy
from typing import Any

from pydantic import TypeAdapter

from gcrl_hpo.agents.config import AgentConfig
from gcrl_hpo.landscape.axes import SEARCHABLE_FIELDS
from gcrl_hpo.landscape.spec.landscape import LandscapeSpec

__all__ = ["SCHEMA_ID", "landscape_json_schema"]

#: The schema's ``$id``: the file's name in ``studies/``.
SCHEMA_ID = "landscape.schema.json"
_PRIVATE_PREFIX = "gcrl_hpo_"


def _strip_private(node: Any) -> Any:
    """``node`` without the keys the sections use for their own bookkeeping (rules, execution marks)."""
    if isinstance(node, dict):
        return {k: _strip_private(v) for k, v in node.items() if not str(k).startswith(_PRIVATE_PREFIX)}
    if isinstance(node, list):
        return [_strip_private(v) for v in node]
    return node


def _search_space(dimension_ref: dict[str, Any]) -> dict[str, Any]:
    axes: dict[str, Any] = {}
    sampling: dict[str, Any] = {}
    for name in SEARCHABLE_FIELDS:
        if name.startswith("sampling."):
            sampling[name.removeprefix("sampling.")] = dict(dimension_ref)
        else:
            axes[name] = dict(dimension_ref)
    if sampling:
        axes["sampling"] = {"type": "object", "properties": sampling, "additionalProperties": False}
    return {
        "type": "object",
        "description": "The axes: [search_space.<field>] tables of low, high, log (and type, step for integer fields)",
        "properties": axes,
        "additionalProperties": False,
    }


def _agent_config() -> dict[str, Any]:
    schema = TypeAdapter(AgentConfig).json_schema(ref_template="#/$defs/agent_config/$defs/{model}")
    schema["description"] = "AgentConfig fields over the agent's OGBench defaults"
    schema["additionalProperties"] = False
    return schema


def landscape_json_schema() -> dict[str, Any]:
    """The JSON Schema of a landscape spec file."""
    schema = _strip_private(TypeAdapter(LandscapeSpec).json_schema())
    properties = schema["properties"]
    properties["search_space"] = _search_space({"$ref": "#/$defs/Dimension"})
    properties.pop("agent_overrides")
    agent = _agent_config()
    schema.setdefault("$defs", {})["agent_config"] = copy.deepcopy(agent)
    properties["agent_config"] = {"$ref": "#/$defs/agent_config"}
    properties["numerics"] = {
        "type": "integer",
        "minimum": 1,
        "description": "the numerics revision of the code that stored the spec (written by gcrl-hpo; leave it out)",
    }
    schema["$defs"].pop("SearchSpace", None)
    order = ["name", "agent", "dataset", "dataset_dir", "seeds", "device", "precision", "numerics", "search_space"]
    rest = [key for key in properties if key not in order]
    schema["properties"] = {key: properties[key] for key in [*order, *rest] if key in properties}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "gcrl-hpo landscape spec",
        "description": "A landscape: one agent × one OGBench dataset × one search space × one Sobol design, in phases",
        **{k: v for k, v in schema.items() if k not in ("title", "description")},
    }
