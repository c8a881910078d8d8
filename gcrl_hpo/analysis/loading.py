"""Reading a landscape out of the storage for the analysis: the one module of :mod:`gcrl_hpo.analysis` that touches it.

:func:`load_landscape` reads a landscape through the schema readers (:func:`~gcrl_hpo.storage.schema.read_landscape`,
:func:`~gcrl_hpo.storage.frames.phase_table`) into a :class:`LandscapeData`: its record, one row per (phase,
COMPLETE configuration) with the per-seed results and diagnostics (those recomputed by ``gcrl-hpo diagnose`` in
place of the trial-time ones where asked), where each phase stands, and which probe produced the diagnostics.
:class:`StoredRawArrays` finds a trial's raw-array artifact and decodes it with
:func:`~gcrl_hpo.storage.raw_arrays.decode_raw_arrays`. The tables (:mod:`gcrl_hpo.analysis.tables`) and figures
are computed from these objects alone.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from optuna.storages import BaseStorage

from gcrl_hpo.agents.config import HIERARCHICAL_AGENTS, VALUE_FREE_AGENTS
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.metrics.extraction import TRAINING_DIAGNOSTIC_NAMES
from gcrl_hpo.storage.frames import phase_table
from gcrl_hpo.storage.raw_arrays import RawArrays, RawArraysError, decode_raw_arrays
from gcrl_hpo.storage.schema import (
    PARAM_NAMES,
    LandscapeRecord,
    SchemaError,
    StudyAttr,
    TrialAttr,
    diagnostics_filename,
    read_landscape,
    recomputed_diagnostics,
)

__all__ = [
    "AGENT_LABELS",
    "AXIS_LABELS",
    "DIAGNOSTIC_SOURCES",
    "EXTRACTOR_LABELS",
    "Axis",
    "LandscapeData",
    "PhaseStatus",
    "Probe",
    "RawArraySource",
    "StoredRawArrays",
    "axis_label",
    "best_config",
    "diagnostic_matrix",
    "load_landscape",
    "per_seed_matrix",
    "spec_probe",
]

#: Display names of the agents.
AGENT_LABELS: dict[str, str] = {
    "gciql": "GCIQL",
    "gcivl": "GCIVL",
    "qrl": "QRL",
    "crl": "CRL",
    "gcbc": "GCBC",
    "hiql": "HIQL",
}
#: Display names of the policy extractors (``AgentConfig.extractor``).
EXTRACTOR_LABELS: dict[str, str] = {"awr": "AWR", "ddpgbc": "DDPG+BC"}
#: Short display names of the axes (any other axis is shown by its name).
AXIS_LABELS: dict[str, str] = {"learning_rate": "η", "awr_temperature": "α", "high_alpha": "α_h", "low_alpha": "α_l"}


def axis_label(name: str) -> str:
    """An axis as the tables show it: η, α, HIQL's α_h and α_l, or its own name (``expectile``,
    ``sampling.value_p_randomgoal``)."""
    return AXIS_LABELS.get(name, name)


@dataclass(frozen=True)
class Axis:
    """One axis of a landscape's search space, as stored in the spec's ``search_space`` (η and α first).

    Attributes:
        name: the trial param's name (an :class:`~gcrl_hpo.agents.config.AgentConfig` field, dotted for a nested one).
        low, high: the range (``low == high``: a pinned axis, :attr:`pinned`). log: sampled on a log scale.
        integer: an ``IntDistribution`` (``type = "int"``). step: the grid step of an integer or stepped axis, if
        stored.
    """

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    step: float | None = None

    @property
    def label(self) -> str:
        return axis_label(self.name)

    @property
    def pinned(self) -> bool:
        """``low == high``: every configuration takes this one value; not an axis of the analysis."""
        return self.low == self.high

    @property
    def pinned_text(self) -> str:
        """``α pinned at 10``: how tables and figures name a pinned axis (four significant digits)."""
        value = int(round(self.low)) if self.integer else self.low
        return f"{self.label} pinned at {value:.4g}"

    def scaled(self, values: object) -> np.ndarray:
        """The values on the axis's own scale: log₁₀ where the axis is log, else as they are."""
        array = np.asarray(values, dtype=float)
        if not self.log:
            return array
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.log10(array)


def _axes_from_spec(spec: Mapping[str, Any] | None) -> tuple[Axis, ...]:
    """The axes of a stored spec's ``search_space`` (``{name: {low, high, log[, type][, step]}}``), η and α first
    whatever the stored order; the paper's defaults for η and α when the spec holds none."""
    space = dict((spec or {}).get("search_space") or {})
    defaults = {
        "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
        "awr_temperature": {"low": 0.0, "high": 30.0},
    }
    names = list(PARAM_NAMES) + [name for name in space if name not in PARAM_NAMES]
    axes = []
    for name in names:
        entry = space.get(name) or defaults.get(name) or {}
        try:
            step = entry.get("step")
            axes.append(
                Axis(
                    name=str(name),
                    low=float(entry["low"]),
                    high=float(entry["high"]),
                    log=bool(entry.get("log", False)),
                    integer=str(entry.get("type", "float")) == "int",
                    step=None if step is None else float(step),
                )
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SchemaError(f"search_space.{name}: {err!s} (expected {{low, high, log}})") from None
    return tuple(axes)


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
        return _axes_from_spec(self.record.spec)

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


DIAGNOSTIC_SOURCES = ("auto", "trial", "recomputed")


@dataclass(frozen=True)
class Probe:
    """The probe that produced a row's extraction diagnostics.

    Attributes:
        negatives: ``"cross"`` (the other anchors' matched goals of the batch, the paper's B × B cross-goal matrix)
            or ``"random"`` (uniformly random validation states). num_negatives: K.
        num_batches, batch_size: M_b and B of the anchors.
        source: ``"spec"`` (the landscape's ``[diagnostics]``, what the workers used) or ``"recomputed"``
            (``gcrl-hpo diagnose``'s settings).
    """

    negatives: str
    num_negatives: int
    num_batches: int
    batch_size: int
    source: str

    def describe(self) -> str:
        """E.g. ``cross-goal negatives (K = 255: the other anchors' matched goals; 10 batches × 256 anchors)``."""
        anchors = f"{self.num_batches} batches × {self.batch_size} anchors"
        if self.negatives == "cross":
            return f"cross-goal negatives (K = {self.num_negatives}: the other anchors' matched goals; {anchors})"
        return f"random negatives (K = {self.num_negatives} uniformly random validation states; {anchors})"


def spec_probe(spec: Mapping[str, Any] | None) -> Probe:
    """The probe of a stored spec's ``diagnostics`` section, read by the rule of
    :class:`~gcrl_hpo.landscape.spec.DiagnosticsSpec`: ``negative_goals`` when stored; a section without it that
    carries ``negatives`` = K is random negatives; none at all is the default, cross-goal."""
    section = dict((spec or {}).get("diagnostics") or {})
    batch_size = int(section.get("batch_size", 256))
    kind = section.get("negative_goals") or ("random" if section.get("negatives") is not None else "cross")
    k = section.get("negatives")
    k = batch_size - 1 if kind == "cross" else int(255 if k is None else k)
    return Probe(str(kind), int(k), int(section.get("batches", 10)), batch_size, "spec")


def _recomputed_probe(settings: Mapping[str, Any]) -> Probe:
    return Probe(
        negatives=str(settings.get("negatives", "random")),
        num_negatives=int(settings.get("num_negatives", 0)),
        num_batches=int(settings.get("num_batches", 0)),
        batch_size=int(settings.get("batch_size", 0)),
        source="recomputed",
    )


def _overlay_recomputed(results: pd.DataFrame, record: LandscapeRecord, source: str) -> tuple[pd.DataFrame, list[str]]:
    """Put the diagnostics recomputed by ``gcrl-hpo diagnose`` (phase attribute ``diagnostics_recomputed``) in the
    ``diagnostics`` column where ``source`` asks for them; add ``diagnostics_source``, ``diagnostics_artifact`` and
    ``probe`` (the :class:`Probe` behind the row's diagnostics).

    A recomputed entry counts only for the trial it was computed from (same trial number). Recomputed values replace
    the trial's of the same name; the trial-time-only ``train_ess`` and ``train_ess_256`` are kept.
    """
    if source not in DIAGNOSTIC_SOURCES:
        raise GcrlHpoError(f"diagnostics source {source!r}: use one of {', '.join(DIAGNOSTIC_SOURCES)}")
    results = results.copy()
    sources, artifacts, diagnostics, probes, notes = [], [], [], [], []
    own_probe = spec_probe(record.spec)
    recomputed, settings = {}, {}
    for phase in record.phases:
        value = phase.user_attrs.get(StudyAttr.RECOMPUTED_DIAGNOSTICS)
        if value and source != "trial":
            recomputed[phase.phase], settings[phase.phase] = recomputed_diagnostics(value), value.get("settings", {})
    used: dict[int, int] = {}
    for _, row in results.iterrows():
        own = row["diagnostics"] or {}
        trial_only = {k: v for k, v in own.items() if k in TRAINING_DIAGNOSTIC_NAMES}
        entry = recomputed.get(int(row["phase"]), {}).get(int(row["config_index"]))
        if entry is not None and int(entry["trial_number"]) == int(row["trial_number"]):
            diagnostics.append({**trial_only, **entry["diagnostics"]})
            sources.append("recomputed")
            artifacts.append(entry.get("artifact"))
            probes.append(_recomputed_probe(settings[int(row["phase"])]))
            used[int(row["phase"])] = used.get(int(row["phase"]), 0) + 1
        else:
            # --diagnostics recomputed and this configuration has none: only the trial-time-only values remain
            diagnostics.append(trial_only if source == "recomputed" else row["diagnostics"])
            sources.append("none" if source == "recomputed" else ("trial" if own else None))
            artifacts.append(None)
            probes.append(own_probe)
    results["diagnostics"] = diagnostics
    results["probe"] = probes
    results["diagnostics_source"] = sources
    results["diagnostics_artifact"] = artifacts
    for phase, count in sorted(used.items()):
        s = settings[phase]
        total = int((results["phase"] == phase).sum())
        notes.append(
            f"phase {phase}: diagnostics of {count}/{total} configurations recomputed by gcrl-hpo diagnose "
            f"({s.get('num_batches')} × {s.get('batch_size')} anchors, K = {s.get('num_negatives')} "
            f"{s.get('negatives')} negatives)"
        )
    return results, notes


def load_landscape(storage: BaseStorage, name: str, diagnostics: str = "auto") -> LandscapeData:
    """Read landscape ``name`` from the storage (:class:`LandscapeNotFoundError` if there is none).

    ``diagnostics`` is :attr:`AnalysisOptions.diagnostics`.
    """
    record = read_landscape(storage, name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = phase_table(storage, name, strict=False)
    results, overlay_notes = _overlay_recomputed(results, record, diagnostics)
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
    extra = [axis.name for axis in _axes_from_spec(record.spec) if axis.name not in PARAM_NAMES]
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


#: What the analysis calls to get a trial's raw arrays: ``(landscape, phase, result row) -> RawArrays | None``.
RawArraySource = Callable[[LandscapeData, int, pd.Series], "RawArrays | None"]


class StoredRawArrays:
    """Finds a trial's raw-array artifact in the storage and artifact store, and decodes it.

    The artifact is located by (1) the trial attribute ``TrialAttr.DIAGNOSTICS_ARTIFACT`` = ``{artifact_id,
    sha256}`` when the schema defines it and the trial has it (downloaded and sha256-checked), else (2) the trial's
    Optuna artifact record named :func:`~gcrl_hpo.storage.schema.diagnostics_filename` or, failing that, any
    ``*diagnostic*.npz`` of the trial (read without a digest to check). ``problems`` collects what went wrong (an
    unreadable or malformed artifact).
    """

    def __init__(self, storage: BaseStorage, artifact_store: Any | None) -> None:
        self.storage = storage
        self.artifact_store = artifact_store
        self.problems: list[str] = []
        self._study_ids: dict[str, int] = {}

    def __call__(self, landscape: LandscapeData, phase: int, row: pd.Series) -> RawArrays | None:
        if self.artifact_store is None:
            return None
        from optuna.artifacts import get_all_artifact_meta

        from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes

        name = str(row["study_name"])
        where = f"{landscape.name} phase {phase} config {int(row['config_index'])}"
        try:
            if name not in self._study_ids:
                self._study_ids[name] = self.storage.get_study_id_from_name(name)
            trial_id = self.storage.get_trial_id_from_study_id_trial_number(
                self._study_ids[name], int(row["trial_number"])
            )
            trial = self.storage.get_trial(trial_id)
            key = getattr(TrialAttr, "DIAGNOSTICS_ARTIFACT", None)  # the key, where the schema defines it
            ref = trial.user_attrs.get(key) if key else None
            recomputed = row.get("diagnostics_artifact")
            if row.get("diagnostics_source") == "recomputed" and isinstance(recomputed, Mapping):
                ref = recomputed  # a study artifact written by gcrl-hpo diagnose
            elif row.get("diagnostics_source") == "none":
                return None
            if isinstance(ref, Mapping) and "artifact_id" in ref and "sha256" in ref:
                data = download_bytes(self.artifact_store, str(ref["artifact_id"]), str(ref["sha256"]))
                return decode_raw_arrays(data, where)
            filename = diagnostics_filename(landscape.name, phase, int(row["config_index"]))
            metas = get_all_artifact_meta(trial, storage=self.storage)
            exact = [m for m in metas if m.filename == filename]
            loose = [m for m in metas if m.filename.endswith(".npz") and "diagnostic" in m.filename]
            metas = exact or loose
            if not metas:
                return None
            with self.artifact_store.open_reader(metas[-1].artifact_id) as reader:
                data = reader.read()
            return decode_raw_arrays(data, where)
        except (ArtifactError, RawArraysError, OSError, KeyError) as err:
            self.problems.append(f"{where}: {err}")
            return None
