"""Reading a landscape out of the storage for the analysis.

:func:`load_landscape` reads a landscape through the schema readers (:func:`~gcrl_hpo.storage.schema.read_landscape`,
:func:`~gcrl_hpo.storage.frames.phase_table`) into a :class:`LandscapeData`: its record, one row per (phase,
COMPLETE configuration) with the per-seed results and diagnostics (those recomputed by ``gcrl-hpo diagnose`` in
place of the trial-time ones where asked, :mod:`gcrl_hpo.analysis.diagnostic_sources`), where each phase stands,
and which probe produced the diagnostics. With :class:`~gcrl_hpo.analysis.stored_raw_arrays.StoredRawArrays` (a
trial's raw-array artifact), it is the analysis's only reader of the storage: the tables
(:mod:`gcrl_hpo.analysis.tables`) and figures are computed from these objects alone.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from optuna.storages import BaseStorage

from gcrl_hpo.agents.config import HIERARCHICAL_AGENTS, VALUE_FREE_AGENTS
from gcrl_hpo.analysis.axes import Axis, axes_from_spec
from gcrl_hpo.analysis.diagnostic_sources import Probe, overlay_recomputed, spec_probe
from gcrl_hpo.analysis.labels import AGENT_LABELS, EXTRACTOR_LABELS
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.frames import phase_table
from gcrl_hpo.storage.schema import PARAM_NAMES, LandscapeRecord, SchemaError, read_landscape

__all__ = ["LandscapeData", "PhaseStatus", "best_config", "diagnostic_matrix", "load_landscape", "per_seed_matrix"]


@dataclass(frozen=True)
class PhaseStatus:
    """Where one phase of a landscape stands in the storage."""

    phase: int
    exists: bool
    status: str | None
    configs_done: int
    design_size: int
    start_step: int | None = None
    end_step: int | None = None

    @property
    def complete(self) -> bool:
        """Every configuration of the design has its COMPLETE trial."""
        return self.exists and self.design_size > 0 and self.configs_done >= self.design_size

    def describe(self) -> str:
        if not self.exists:
            return f"phase {self.phase}: not started"
        state = "complete" if self.complete else "incomplete"
        return f"phase {self.phase}: {self.configs_done}/{self.design_size} configurations ({state})"


@dataclass
class LandscapeData:
    """One landscape as read from the storage: its record, its per-configuration results and where it stands.

    Attributes:
        name, agent, dataset: the landscape (agent and dataset from the stored spec).
        num_phases: P. design_size: |C|. seeds: K (from the spec).
        record: the typed study attributes (:class:`~gcrl_hpo.storage.schema.LandscapeRecord`).
        results: :func:`~gcrl_hpo.storage.frames.phase_table` (one row per phase × COMPLETE configuration), with one
            column per axis (``learning_rate``, ``awr_temperature`` and any extra axis by its name, pinned ones
            included: :attr:`space_axes`).
        phases: the status of phases 1..P (those not started included).
        warnings: what the readers warned about (e.g. duplicate COMPLETE trials of a configuration).
    """

    name: str
    agent: str
    dataset: str
    num_phases: int
    design_size: int
    seeds: int
    record: LandscapeRecord
    results: pd.DataFrame
    phases: list[PhaseStatus]
    warnings: list[str] = field(default_factory=list)

    @property
    def environment(self) -> str:
        return self.dataset

    @property
    def algorithm(self) -> str:
        """The agent's display name; with the extractor in brackets when it is not AWR (``GCIQL (DDPG+BC)``)."""
        label = AGENT_LABELS.get(self.agent, self.agent.upper())
        return label if self.extractor == "awr" else f"{label} ({self.extractor_label})"

    @property
    def complete(self) -> bool:
        return all(p.complete for p in self.phases)

    @property
    def provenance(self) -> dict[str, Any] | None:
        """The first phase's provenance (the code, libraries and machine that created it), if recorded."""
        return next((p.provenance for p in self.record.phases if p.provenance), None)

    @property
    def agent_config(self) -> dict[str, Any]:
        """The resolved agent config stored with the landscape (a phase's ``agent_config``), else the spec's
        ``[agent_config]`` overrides; ``{}`` when neither is stored."""
        stored = next((p.agent_config for p in self.record.phases if p.agent_config), None)
        return dict(stored or (self.record.spec or {}).get("agent_config") or {})

    @property
    def extractor(self) -> str:
        """The policy extractor, ``AgentConfig.extractor``: ``"awr"`` (the paper's; also when none is stored) or
        ``"ddpgbc"``."""
        return str(self.agent_config.get("extractor") or "awr")

    @property
    def hierarchical(self) -> bool:
        """Whether the agent has two AWR levels (HIQL): its trials carry ``low_*`` and ``high_*`` diagnostics."""
        return self.agent in HIERARCHICAL_AGENTS

    @property
    def has_value(self) -> bool:
        """Whether the agent learns a value (GCBC does not: none of the extraction diagnostics applies to it)."""
        return self.agent not in VALUE_FREE_AGENTS

    @property
    def awr(self) -> bool:
        """Whether the policy is extracted by AWR weights, the only extraction the AWR-weight diagnostics (ESS, Top-5,
        Sat) apply to (GCBC clones every sample alike: no)."""
        return self.extractor == "awr" and self.has_value

    @property
    def extractor_label(self) -> str:
        return EXTRACTOR_LABELS.get(self.extractor, self.extractor)

    @property
    def space_axes(self) -> tuple[Axis, ...]:
        """Every axis of the stored search space, pinned ones included (η and α first, then the spec's extra axes in
        their stored order); each is a column of :attr:`results`."""
        return axes_from_spec(self.record.spec)

    @property
    def axes(self) -> tuple[Axis, ...]:
        """The axes of the analysis: the swept axes of the search space (``low < high``) in :attr:`space_axes`'
        order. A pinned axis (``low == high``, :attr:`pinned_axes`) is left out: it has one value, so min–max
        scaling, R², partial dependence, fANOVA and the figure's slice have nothing to do with it."""
        return tuple(axis for axis in self.space_axes if not axis.pinned)

    @property
    def pinned_axes(self) -> tuple[Axis, ...]:
        """The pinned axes (``low == high``): every configuration carries that value (empty for most landscapes)."""
        return tuple(axis for axis in self.space_axes if axis.pinned)

    @property
    def axis_names(self) -> tuple[str, ...]:
        """The names of :attr:`axes` (the swept axes); each is a column of :attr:`results`."""
        return tuple(axis.name for axis in self.axes)

    @property
    def extra_axes(self) -> tuple[Axis, ...]:
        """The swept axes beyond η and α (empty for the paper's (η, α) landscape)."""
        return tuple(axis for axis in self.axes if axis.name not in PARAM_NAMES)

    @property
    def plane(self) -> bool:
        """Whether the swept axes are exactly the paper's (η, α): the tables and the figure then take the paper's
        own forms; any other landscape (more axes, or η or α pinned) their d-dimensional ones."""
        return self.axis_names == tuple(PARAM_NAMES)

    @property
    def pinned_text(self) -> str:
        """``α pinned at 10, expectile pinned at 0.7`` (``""`` without pinned axes)."""
        return ", ".join(axis.pinned_text for axis in self.pinned_axes)

    def axis(self, name: str) -> Axis:
        """The swept axis ``name``; :class:`GcrlHpoError` naming the landscape's swept axes if it has none of that
        name (saying so where ``name`` is pinned)."""
        for axis in self.axes:
            if axis.name == name:
                return axis
        pinned = [axis for axis in self.pinned_axes if axis.name == name]
        why = f"{name!r} is pinned ({pinned[0].pinned_text})" if pinned else f"no axis {name!r}"
        raise GcrlHpoError(f"{self.name} has {why}; its swept axes are {', '.join(self.axis_names)}")

    @property
    def train_batch_size(self) -> int | None:
        """The training minibatch size B of the agent config stored with the landscape (``None`` if none is)."""
        config = next((p.agent_config for p in self.record.phases if p.agent_config), None) or {}
        size = config.get("batch_size")
        return int(size) if size is not None else None

    @property
    def probe(self) -> Probe:
        """The probe of the per-trial diagnostics (the landscape's stored ``[diagnostics]``)."""
        return spec_probe(self.record.spec)

    def status(self, phase: int) -> PhaseStatus:
        for status in self.phases:
            if status.phase == phase:
                return status
        return PhaseStatus(phase=phase, exists=False, status=None, configs_done=0, design_size=self.design_size)

    def phase_results(self, phase: int) -> pd.DataFrame:
        """The rows of ``phase`` sorted by configuration, only those with finite success on every seed."""
        rows = self.results[self.results["phase"] == phase]
        keep = [bool(s) and all(math.isfinite(v) for v in s) for s in rows["success"]]
        return rows[keep].sort_values("config_index").reset_index(drop=True)

    def phases_with_results(self) -> list[int]:
        return sorted(int(p) for p in self.results["phase"].unique())

    def missing(self) -> list[str]:
        """What is not in the storage yet, one line per unfinished phase."""
        return [status.describe() for status in self.phases if not status.complete]

    def target_phase(self, requested: int | None) -> tuple[int | None, list[str]]:
        """The phase analysed as "T" and the notes explaining a substitution (see the module docstring)."""
        usable = {p for p in self.phases_with_results() if not self.phase_results(p).empty}
        if requested is not None:
            status = self.status(requested)
            if requested not in usable:
                return None, [f"{self.name}: phase {requested} has no results ({status.describe()})"]
            notes = [] if status.complete else [f"{self.name}: {status.describe()}; analysed as far as it goes"]
            return requested, notes
        final = self.status(self.num_phases)
        if final.complete and self.num_phases in usable:
            return self.num_phases, []
        complete = [p.phase for p in self.phases if p.complete and p.phase in usable]
        if complete:
            return complete[-1], [f"{self.name}: final {final.describe()}; using phase {complete[-1]} as T"]
        with_results = sorted(usable)
        if with_results:
            phase = with_results[-1]
            return phase, [f"{self.name}: no phase complete yet; using {self.status(phase).describe()} as T (partial)"]
        return None, [f"{self.name}: no configuration has a result yet"]


def load_landscape(storage: BaseStorage, name: str, diagnostics: str = "auto") -> LandscapeData:
    """Read landscape ``name`` from the storage (:class:`LandscapeNotFoundError` if there is none).

    ``diagnostics`` is :attr:`AnalysisOptions.diagnostics`.
    """
    record = read_landscape(storage, name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = phase_table(storage, name, strict=False)
    results, overlay_notes = overlay_recomputed(results, record, diagnostics)
    results = _with_axis_columns(storage, record, results)
    spec = record.spec or {}
    num_phases = record.num_phases or max(p.phase for p in record.phases)
    design_size = _design_size(record, spec)
    seeds = int(spec.get("seeds") or 0)
    counts = results.groupby("phase")["config_index"].nunique().to_dict() if not results.empty else {}
    phases = []
    for index in range(1, num_phases + 1):
        found = next((p for p in record.phases if p.phase == index), None)
        phases.append(
            PhaseStatus(
                phase=index,
                exists=found is not None,
                status=found.status if found is not None else None,
                configs_done=int(counts.get(index, 0)),
                design_size=design_size,
                start_step=found.start_step if found is not None else None,
                end_step=found.end_step if found is not None else None,
            )
        )
    return LandscapeData(
        name=name,
        agent=str(spec.get("agent", "unknown")),
        dataset=str(spec.get("dataset", "unknown")),
        num_phases=num_phases,
        design_size=design_size,
        seeds=seeds,
        record=record,
        results=results,
        phases=phases,
        warnings=[str(w.message) for w in caught] + overlay_notes,
    )


def _with_axis_columns(storage: BaseStorage, record: LandscapeRecord, results: pd.DataFrame) -> pd.DataFrame:
    """``results`` with one float column per axis beyond η and α, named after the axis: the schema's
    :func:`~gcrl_hpo.storage.frames.phase_table` gives them; a column it does not give is read from the rows'
    ``params`` (``{axis: value}``) where present, else from the COMPLETE trials' Optuna params."""
    extra = [axis.name for axis in axes_from_spec(record.spec) if axis.name not in PARAM_NAMES]
    extra = [name for name in extra if name not in results.columns]
    if not extra:
        return results
    results = results.copy()
    if "params" in results.columns:
        params = [dict(p or {}) for p in results["params"]]
    else:
        from optuna.trial import TrialState

        by_trial: dict[tuple[str, int], Mapping[str, Any]] = {}
        for phase in record.phases:
            study_id = storage.get_study_id_from_name(phase.study_name)
            for trial in storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.COMPLETE,)):
                by_trial[(phase.study_name, trial.number)] = trial.params
        params = [
            dict(by_trial.get((str(name), int(number)), {}))
            for name, number in zip(results["study_name"], results["trial_number"], strict=True)
        ]
    for name in extra:
        results[name] = [float(p[name]) if p.get(name) is not None else math.nan for p in params]
    return results


def _design_size(record: LandscapeRecord, spec: Mapping[str, Any]) -> int:
    for phase in record.phases:
        if phase.design:
            return len(phase.design)
    design = spec.get("design") or {}
    return int(design.get("size") or 0)


def best_config(landscape: LandscapeData, phase: int, rows: pd.DataFrame | None = None) -> pd.Series | None:
    """The best configuration's row of ``phase``: the stored ``best`` of a complete phase, else the same rule
    (highest mean success; ties by mean R_dist, then the lower configuration index) on the results so far."""
    rows = landscape.phase_results(phase) if rows is None else rows
    if rows.empty:
        return None
    try:
        stored = landscape.record.phase(phase).best
    except GcrlHpoError:
        stored = None
    if stored is not None:
        match = rows[rows["config_index"] == stored.config_index]
        if not match.empty:
            return match.iloc[0]
    order = rows.assign(_v=-rows["value"], _r=-rows["r_dist_mean"].fillna(0.0))
    return order.sort_values(["_v", "_r", "config_index"], kind="stable").iloc[0].drop(["_v", "_r"])


def per_seed_matrix(column: Iterable[Sequence[float]], what: str) -> np.ndarray:
    """``[N, K]`` from per-configuration per-seed tuples (one seed count for all)."""
    values = [tuple(v) for v in column]
    lengths = {len(v) for v in values}
    if len(lengths) > 1:
        raise SchemaError(f"{what}: configurations have different numbers of seeds ({sorted(lengths)})")
    return np.array(values, dtype=float).reshape(len(values), -1)


def diagnostic_matrix(rows: pd.DataFrame, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(values [N, K], has [N])``: the per-seed diagnostic ``name`` of each result row (a row of
    :meth:`LandscapeData.phase_results`). A row without it is NaN with ``has`` False; a seed that was not evaluated
    (a diverged member, stored as ``null``) is NaN in a row that still counts."""
    k = max((len(s) for s in rows["seeds"]), default=0)
    values = np.full((len(rows), k), np.nan)
    has = np.zeros(len(rows), dtype=bool)
    for i, (diag, seeds) in enumerate(zip(rows["diagnostics"], rows["seeds"], strict=True)):
        series = (diag or {}).get(name)
        if series is not None and len(series) == len(seeds) == k:
            values[i] = series
            has[i] = bool(np.any(np.isfinite(series)))
    return values, has
