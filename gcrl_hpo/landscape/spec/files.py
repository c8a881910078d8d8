"""Reading specs: a TOML file (:func:`load_spec`) or its JSON-able dict (:func:`spec_from_dict`) into a
:class:`~gcrl_hpo.landscape.spec.landscape.LandscapeSpec`. Tables and keys are checked here (unknown keys with the
closest allowed one, missing required fields); values by the sections themselves."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gcrl_hpo.agents.config import AGENT_NAMES
from gcrl_hpo.landscape.axes import SEARCHABLE_FIELDS, field_type
from gcrl_hpo.landscape.numerics import check_numerics_value
from gcrl_hpo.landscape.spec.errors import SpecError, check_keys, invalid, show_value, table, under, unknown_key
from gcrl_hpo.landscape.spec.landscape import LandscapeSpec
from gcrl_hpo.landscape.spec.search_space import DEFAULT_DIMENSIONS, PARAM_NAMES, Dimension, SearchSpace, type_rule
from gcrl_hpo.landscape.spec.sections import (
    CheckpointSpec,
    DesignSpec,
    DiagnosticsSpec,
    EvaluationSpec,
    PhaseSpec,
    TuningSpec,
    WorkerSpec,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = ["TOP_KEYS", "load_spec", "spec_from_dict"]

#: The keys of a spec file's top level.
TOP_KEYS = (
    "name",
    "agent",
    "dataset",
    "dataset_dir",
    "seeds",
    "device",
    "precision",
    "numerics",
    "search_space",
    "design",
    "phases",
    "evaluation",
    "agent_config",
    "worker",
    "checkpoints",
    "diagnostics",
    "tuning",
)
_DIMENSION_KEYS = tuple(f.name for f in dataclasses.fields(Dimension))
_PHASE_KEYS = tuple(f.name for f in dataclasses.fields(PhaseSpec))
_CALIBRATION_KEYS = ("count", "max_steps", "threshold", "eval_steps")
_SECTIONS = (
    ("design", DesignSpec),
    ("evaluation", EvaluationSpec),
    ("worker", WorkerSpec),
    ("checkpoints", CheckpointSpec),
    ("diagnostics", DiagnosticsSpec),
)
_REQUIRED_HINT = {
    "name": "letters, digits, '-', '_', '.'",
    "agent": f"one of {', '.join(sorted(AGENT_NAMES))}",
    "dataset": "an OGBench dataset name, e.g. 'cube-single-play-v0'",
}


def _search_space_tables(data: Mapping[str, Any]) -> dict[str, Any]:
    """``[search_space]`` flattened to ``{axis name: table}``: ``[search_space.sampling.<p>]`` and the stored form
    ``"sampling.<p>"`` both become ``sampling.<p>``; unknown names are refused with a suggestion."""
    value = data.get("search_space", {})
    if not isinstance(value, Mapping):
        raise SpecError(
            "search_space",
            f"{show_value(value)} is invalid: must be a table ([search_space]) of axes {', '.join(SEARCHABLE_FIELDS)}",
        )
    flat: dict[str, Any] = {}
    for key, entry in value.items():
        if key == "sampling" and isinstance(entry, Mapping):
            for sub, axis in entry.items():
                flat[f"sampling.{sub}"] = axis
        else:
            flat[str(key)] = entry
    for key in flat:
        if key not in SEARCHABLE_FIELDS:
            raise unknown_key("search_space", key, SEARCHABLE_FIELDS)
    return flat


def _parse_search_space(data: Mapping[str, Any]) -> SearchSpace:
    tables = _search_space_tables(data)
    dims: dict[str, Dimension] = {}
    for name in SEARCHABLE_FIELDS:
        if name not in tables and name not in PARAM_NAMES:
            continue
        path = f"search_space.{name}"
        entries = table(tables, name, "search_space", _DIMENSION_KEYS)
        kind = field_type(name)
        if entries.get("type", "float") != kind or (kind == "int" and "type" not in entries):
            shown = entries.get("type")
            if shown is None:
                raise SpecError(f"{path}.type", f"missing: {type_rule(name)}")
            raise invalid(f"{path}.type", shown, type_rule(name))
        if name in PARAM_NAMES:
            entries = {**DEFAULT_DIMENSIONS[name].to_dict(), **entries}
        else:
            missing = [key for key in ("low", "high") if key not in entries]
            if missing:
                raise SpecError(
                    f"{path}.{missing[0]}", "missing: an extra axis needs both bounds (low = ..., high = ...)"
                )
        with under(path):
            dims[name] = Dimension(**entries)
    with under("search_space"):
        return SearchSpace.from_dimensions(dims)


def _parse_phases(data: Mapping[str, Any]) -> PhaseSpec:
    if "phases" not in data:
        raise SpecError(
            "phases",
            "missing: give a [phases] table with steps = [t_1, …, t_P] (e.g. the paper's table) or calibrate = true",
        )
    entries = table(data, "phases", "", _PHASE_KEYS)
    if "steps" in entries and entries.get("calibrate") is not True:
        for key in _CALIBRATION_KEYS:
            if key in entries:
                raise invalid(
                    f"phases.{key}",
                    entries[key],
                    "only used with calibrate = true (with steps, P = len(steps) and the steps are given)",
                )
    with under("phases"):
        return PhaseSpec(**entries)


def spec_from_dict(data: Mapping[str, Any], *, source: str | None = None) -> LandscapeSpec:
    """Validate a spec dict (a parsed TOML file, or :meth:`LandscapeSpec.to_dict` read back from storage).

    ``source`` (e.g. the file name) prefixes error messages. Raises :class:`~gcrl_hpo.landscape.spec.SpecError`.
    """
    try:
        return _parse(data)
    except SpecError as err:
        raise (err.with_source(source) if source else err) from None


def _parse(data: Mapping[str, Any]) -> LandscapeSpec:
    if not isinstance(data, Mapping):
        raise SpecError(None, f"a landscape spec must be a table (dict), got {type(data).__name__}")
    check_keys(data, "", TOP_KEYS)
    for key in ("name", "agent", "dataset"):
        if key not in data:
            raise SpecError(key, f"missing: every landscape spec needs {key} = ... ({_REQUIRED_HINT[key]})")
    sections: dict[str, Any] = {"search_space": _parse_search_space(data), "phases": _parse_phases(data)}
    for key, kind in _SECTIONS:
        entries = table(data, key, "", [f.name for f in dataclasses.fields(kind)])
        with under(key):
            sections[key] = kind(**entries)
    if "tuning" in data:
        entries = table(data, "tuning", "", [f.name for f in dataclasses.fields(TuningSpec)])
        with under("tuning"):
            sections["tuning"] = TuningSpec(**entries)
    if "numerics" in data:  # the revision a stored spec was written with: checked on resume, not part of a spec
        try:
            check_numerics_value(data["numerics"])
        except ValueError as err:
            raise invalid("numerics", data["numerics"], str(err)) from None
    scalars = {
        k: data[k] for k in ("name", "agent", "dataset", "dataset_dir", "seeds", "device", "precision") if k in data
    }
    return LandscapeSpec(**scalars, **sections, agent_overrides=data.get("agent_config", {}))


def load_spec(path: str | Path) -> LandscapeSpec:
    """Read and validate a landscape spec TOML file. Raises :class:`~gcrl_hpo.landscape.spec.SpecError` naming the
    file (and line for TOML syntax errors)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(None, f"spec file {source} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError(None, f"cannot read spec file {source}: {err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(None, f"malformed TOML: {err}", source=source) from None
    return spec_from_dict(data, source=source)
