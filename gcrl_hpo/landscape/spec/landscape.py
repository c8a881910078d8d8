"""A whole landscape spec (:class:`LandscapeSpec`): agent × dataset × search space × Sobol design × phases, its
checks across sections, and its identity (every field not marked as an execution setting)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import field, fields
from typing import Annotated, Any

from gcrl_hpo.agents.config import (
    AGENT_NAMES,
    PRECISIONS,
    VALUE_FREE_AGENTS,
    AgentConfig,
    PrecisionError,
    check_precision,
    default_agent_config,
)
from gcrl_hpo.data.errors import UnknownDatasetError
from gcrl_hpo.data.names import DatasetName, parse_dataset_name
from gcrl_hpo.landscape.axes import HIQL_FIELDS, SHAPE_FIELDS, apply_point, axis_value, sampling_partners
from gcrl_hpo.landscape.numerics import NUMERICS
from gcrl_hpo.landscape.spec.agent_config import AGENT_FIELDS, apply_overrides, checked_overrides, config_rule
from gcrl_hpo.landscape.spec.errors import SpecError, invalid
from gcrl_hpo.landscape.spec.model import StrictInt, StrictStr, execution, is_execution, json_name, rule, spec_section
from gcrl_hpo.landscape.spec.search_space import DEFAULT_DIMENSIONS, Dimension, SearchSpace
from gcrl_hpo.landscape.spec.sections import (
    CheckpointSpec,
    DesignSpec,
    DiagnosticsSpec,
    EvaluationSpec,
    PhaseSpec,
    TuningSpec,
    WorkerSpec,
)

__all__ = ["LandscapeSpec", "execution_paths"]

_MAX_NAME_LENGTH = 128
_NAME_RULE = (
    f"must be 1–{_MAX_NAME_LENGTH} characters of letters, digits, '-', '_' and '.', starting with a letter or digit "
    "(it prefixes the study names '<name>/phase-<i>')"
)
_DEVICE_TYPES = ("cpu", "cuda", "mps", "xpu")
_DEVICE_RULE = "must be a torch device: cpu, cuda, cuda:<index>, mps or xpu"
_DATASET_RULE = "must be an OGBench dataset name, e.g. 'cube-single-play-v0'"


@spec_section(kw_only=True)
class LandscapeSpec:
    """One landscape: agent × dataset × search space × Sobol design × phases (the file format:
    :mod:`gcrl_hpo.landscape.spec`).

    Attributes:
        name: the landscape's name; its phase studies are ``<name>/phase-<i>``.
        agent: ``gciql``, ``gcivl``, ``qrl`` or ``crl`` (stored lower-case).
        dataset: an OGBench dataset name, e.g. ``cube-single-play-v0``.
        dataset_dir: where the dataset files are (relative paths resolve against the working directory of the process
            that loads the data, not the spec file); ``None``: OGBench's default ``~/.ogbench/data``. Execution.
        search_space: the domain: η, α and any extra axes.
        design: the Sobol design's size N = 2^m and seed.
        seeds: training seeds per configuration (members per trial).
        phases: the phase end steps t_ls(i), given or calibrated.
        evaluation: episodes per task and the evaluation seed.
        agent_overrides: the ``[agent_config]`` table: AgentConfig fields over the agent's defaults (JSON form).
        device: the torch device members train on (``cpu``, ``cuda``, ``cuda:1``, ``mps``, ``xpu``). Execution.
        precision: ``float32``, ``bfloat16`` or ``tf32`` (:mod:`gcrl_hpo.agents.precision`). It changes the numbers a
            trial produces, so it is part of the landscape's identity (unlike ``device``).
        worker: how many members a worker trains as one batch, compile, snapshots. Execution.
        checkpoints: which member checkpoints are kept.
        diagnostics: the probe of the extraction diagnostics.
        tuning: ``[tuning]`` (:class:`TuningSpec`): a tuning study for ``gcrl-hpo tune`` (a sampler proposes the
            configurations; ``[design]`` is unused), or ``None`` for a landscape.
    """

    name: Annotated[StrictStr, rule(_NAME_RULE, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", max_length=_MAX_NAME_LENGTH)]
    agent: Annotated[StrictStr, rule(f"must be one of {', '.join(sorted(AGENT_NAMES))}")]
    dataset: Annotated[StrictStr, rule(_DATASET_RULE)]
    phases: Annotated[PhaseSpec, rule("must be a PhaseSpec")]
    dataset_dir: Annotated[
        StrictStr | None, execution("must be a non-empty path string (or left out)", min_length=1)
    ] = None
    search_space: Annotated[SearchSpace, rule("must be a SearchSpace")] = field(default_factory=SearchSpace)
    design: Annotated[DesignSpec, rule("must be a DesignSpec")] = field(default_factory=DesignSpec)
    seeds: Annotated[StrictInt, rule("must be an integer ≥ 1", ge=1)] = 5
    evaluation: Annotated[EvaluationSpec, rule("must be an EvaluationSpec")] = field(default_factory=EvaluationSpec)
    agent_overrides: Annotated[
        Mapping[str, Any], rule(f"must be a table of AgentConfig fields: {', '.join(AGENT_FIELDS)}", key="agent_config")
    ] = field(default_factory=dict, hash=False)
    device: Annotated[StrictStr, execution(_DEVICE_RULE)] = "cpu"
    precision: Annotated[StrictStr, rule(f"must be one of {', '.join(PRECISIONS)}")] = "float32"
    worker: Annotated[WorkerSpec, execution("must be a WorkerSpec")] = field(default_factory=WorkerSpec)
    checkpoints: Annotated[CheckpointSpec, rule("must be a CheckpointSpec")] = field(default_factory=CheckpointSpec)
    diagnostics: Annotated[DiagnosticsSpec, rule("must be a DiagnosticsSpec")] = field(default_factory=DiagnosticsSpec)
    tuning: Annotated[TuningSpec | None, rule("must be a TuningSpec (a [tuning] table)")] = None

    def __post_init__(self) -> None:
        if self.agent.lower() not in AGENT_NAMES:
            raise invalid("agent", self.agent, f"must be one of {', '.join(sorted(AGENT_NAMES))}")
        object.__setattr__(self, "agent", self.agent.lower())
        try:
            parse_dataset_name(self.dataset)
        except UnknownDatasetError as err:
            raise SpecError("dataset", str(err)) from None
        _check_device(self.device)
        try:
            object.__setattr__(self, "precision", check_precision(self.precision))
        except PrecisionError:
            raise invalid("precision", self.precision, f"must be one of {', '.join(PRECISIONS)}") from None
        if self.worker.members_per_worker < self.seeds:
            raise invalid(
                "worker.members_per_worker",
                self.worker.members_per_worker,
                f"must be ≥ seeds = {self.seeds}: a worker trains all seeds of a configuration in one batch",
            )
        object.__setattr__(self, "agent_overrides", checked_overrides(self.agent, self.agent_overrides))
        _pin_alpha_of_value_free_agents(self)
        _check_axes(self)

    # -- derived ------------------------------------------------------------------------------------------------------

    @property
    def dataset_name(self) -> DatasetName:
        """The parsed OGBench dataset name (environment, family, …)."""
        return parse_dataset_name(self.dataset)

    @property
    def num_phases(self) -> int:
        """P, the number of phases (studies)."""
        return self.phases.num_phases

    @property
    def trials_per_claim(self) -> int:
        """The most trials (configurations) a worker claims at once: ⌊members_per_worker / seeds⌋ ≥ 1."""
        return self.worker.members_per_worker // self.seeds

    def agent_config(self) -> AgentConfig:
        """The agent's default :class:`AgentConfig` with the ``[agent_config]`` overrides applied."""
        return apply_overrides(default_agent_config(self.agent), self.agent_overrides)

    def study_name(self, phase_index: int) -> str:
        """The Optuna study of phase ``phase_index`` (1-based): ``<name>/phase-<i>``."""
        is_int = isinstance(phase_index, int) and not isinstance(phase_index, bool)
        if not is_int or not 1 <= phase_index <= self.num_phases:
            raise ValueError(f"phase index {phase_index!r}: must be an integer in 1..{self.num_phases} (1-based)")
        return f"{self.name}/phase-{phase_index}"

    # -- serialisation ------------------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The spec as a JSON-able dict in the file's layout, every default written out, with the code's numerics
        revision; :func:`~gcrl_hpo.landscape.spec.spec_from_dict` reads it back to an equal spec."""
        out: dict[str, Any] = {"name": self.name, "agent": self.agent, "dataset": self.dataset}
        if self.dataset_dir is not None:
            out["dataset_dir"] = self.dataset_dir
        out.update({"seeds": self.seeds, "device": self.device, "precision": self.precision, "numerics": NUMERICS})
        for section in ("search_space", "design", "phases", "evaluation"):
            out[section] = getattr(self, section).to_dict()
        out["agent_config"] = _json_copy(self.agent_overrides)
        for section in ("worker", "checkpoints", "diagnostics"):
            out[section] = getattr(self, section).to_dict()
        if self.tuning is not None:
            out["tuning"] = self.tuning.to_dict()
        return out

    def identity(self) -> dict[str, Any]:
        """What determines this landscape's numbers: :meth:`to_dict` without the execution settings (the fields
        declared with :func:`~gcrl_hpo.landscape.spec.model.execution`) and without the numerics record. Two specs
        of one landscape have equal identities."""
        data = self.to_dict()
        data.pop("numerics")
        for path in execution_paths():
            head, _, rest = path.partition(".")
            if rest:
                data.get(head, {}).pop(rest, None)
                if head in data and not data[head]:
                    del data[head]
            else:
                data.pop(head, None)
        return data


def execution_paths() -> tuple[str, ...]:
    """The dotted spec-file paths of the execution settings (``dataset_dir``, ``device``, ``worker.…``), read from
    the fields' declarations."""
    paths: list[str] = []
    for f in fields(LandscapeSpec):
        if not is_execution(LandscapeSpec, f.name):
            continue
        if f.name == "worker":
            paths.extend(f"worker.{w.name}" for w in fields(WorkerSpec) if is_execution(WorkerSpec, w.name))
        else:
            paths.append(json_name(LandscapeSpec, f.name))
    return tuple(paths)


def _pin_alpha_of_value_free_agents(spec: LandscapeSpec) -> None:
    """An agent with no α (GCBC): α pinned at 0 where the spec leaves the default domain, refused as an axis."""
    if spec.agent not in VALUE_FREE_AGENTS:
        return
    alpha = spec.search_space.awr_temperature
    if alpha == DEFAULT_DIMENSIONS["awr_temperature"]:
        pinned = Dimension(low=0.0, high=0.0, log=False)
        object.__setattr__(spec, "search_space", dataclasses.replace(spec.search_space, awr_temperature=pinned))
    elif not alpha.pinned:
        raise SpecError(
            "search_space.awr_temperature",
            f"{spec.agent} has no α (it learns no value and weighs no samples), so α cannot be an axis. Fix: leave "
            "out [search_space.awr_temperature] (α is then pinned at 0), and sweep learning_rate or another axis",
        )


def _check_axes(spec: LandscapeSpec) -> None:
    """The extra axes against the spec's agent, [agent_config] and phases (what SearchSpace alone cannot check)."""
    base = spec.agent_config()
    for name, dim in spec.search_space.extra:
        path = f"search_space.{name}"
        _check_not_overridden(spec.agent_overrides, name, path)
        if name in HIQL_FIELDS and spec.agent != "hiql":
            raise SpecError(
                path,
                f"is HIQL's (the AWR temperature of one of its two levels); {spec.agent} has one α: sweep "
                "[search_space.awr_temperature] instead",
            )
        own_checkpoints = spec.tuning is not None and spec.tuning.promotion == "halving"
        if name in SHAPE_FIELDS and spec.num_phases > 1 and not own_checkpoints and not dim.pinned:
            raise SpecError(
                path,
                f"changes parameter shapes, but the spec has {spec.num_phases} phases: every phase after the first "
                "continues all configurations from the best configuration's checkpoint, which has one shape. Fix: "
                "use one phase (phases.steps = [t]), set it in [agent_config], or tune it (gcrl-hpo tune with "
                "[tuning] promotion = 'halving': each configuration continues its own checkpoints)",
            )
        if name.startswith("sampling."):
            partners = sampling_partners(name)
            if all(axis_value(base, n) == 0 for n in partners):
                raise SpecError(
                    path,
                    f"cannot be swept: {partners[0]} and {partners[1]} are both 0 in the {spec.agent} configuration, "
                    "so there is no ratio to rescale them by (they must sum to 1 − p). Fix: set one of them "
                    f"> 0 in [agent_config.sampling], or sweep one of them instead",
                )
        for bound in ("low", "high"):
            value = getattr(dim, bound)
            try:
                apply_point(base, {name: value})
            except ValueError as err:
                message = f"gives an invalid {spec.agent} configuration: {config_rule(err)}"
                raise invalid(f"{path}.{bound}", value, message) from None


def _check_not_overridden(overrides: Mapping[str, Any], name: str, path: str) -> None:
    if name.startswith("sampling."):
        key = name.removeprefix("sampling.")
        overlap = key in (overrides.get("sampling") or {})
        where = f"agent_config.sampling.{key}"
    else:
        overlap = name in overrides
        where = f"agent_config.{name}"
    if overlap:
        raise SpecError(
            path,
            f"is an axis and also set in [agent_config] ({where}); which one applies is ambiguous: remove "
            f"{where} (the axis sets it per configuration)",
        )


def _json_copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _json_copy(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_copy(v) for v in value]
    return value


def _check_device(device: str) -> None:
    kind, _, index = device.partition(":")
    if kind not in _DEVICE_TYPES or (index and (not index.isdigit() or kind in ("cpu", "mps"))) or device.endswith(":"):
        raise invalid("device", device, _DEVICE_RULE)
