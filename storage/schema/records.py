"""The typed records of what the storage holds, and the readers analysis uses: a phase study's attributes
(:class:`PhaseRecord`), a landscape's phase studies (:class:`LandscapeRecord`, :func:`read_landscape`,
:func:`list_landscapes`, :func:`read_phase`), one trial (:class:`TrialRecord`, :func:`trial_record`) and a phase's
results by configuration (:func:`completed_configs`, :func:`completed_trials_by_config`, :func:`missing_configs`).
The pandas frames built from them are in :mod:`gcrl_hpo.storage.frames`.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import optuna
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.storage.schema.attributes import (
    OPTIONAL_PER_SEED_ATTRS,
    PARAM_NAMES,
    PER_SEED_ATTRS,
    RELEASED_FROM_ATTR,
    SCHEMA_VERSION,
    STATUS_COMPLETE,
    STUDY_ATTRS,
    StudyAttr,
    TrialAttr,
    check_study_attr,
)
from gcrl_hpo.storage.schema.errors import DuplicateResultError, LandscapeNotFoundError, SchemaError
from gcrl_hpo.storage.schema.names import parse_study_name
from gcrl_hpo.storage.schema.values import BestTrial, CheckpointRef, Lineage, checkpoint_refs, float_or_nan, is_int
from gcrl_hpo.storage.trial_ids import storage_trial_id

__all__ = [
    "LandscapeRecord",
    "PhaseRecord",
    "TrialRecord",
    "completed_configs",
    "completed_trials_by_config",
    "list_landscapes",
    "missing_configs",
    "read_landscape",
    "read_phase",
    "trial_record",
]


# ---------------------------------------------------------------------------------------------------------------------
# Studies


@dataclass(frozen=True)
class PhaseRecord:
    """One phase study's attributes, typed. Fields the study does not (yet) carry are ``None``."""

    study_name: str
    landscape: str
    phase: int
    schema_version: int | None = None
    num_phases: int | None = None
    spec: dict[str, Any] | None = None
    agent_config: dict[str, Any] | None = None
    design: list[dict[str, Any]] | None = None
    phase_steps: tuple[int, ...] | None = None
    start_step: int | None = None
    end_step: int | None = None
    lineage: Lineage | None = None
    best: BestTrial | None = None
    status: str | None = None
    user_attrs: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def complete(self) -> bool:
        return self.status == STATUS_COMPLETE

    @property
    def provenance(self) -> dict[str, Any] | None:
        """The code, libraries and machine of the process that created the phase (absent in older phases)."""
        return self.user_attrs.get(StudyAttr.PROVENANCE)

    @classmethod
    def from_study(cls, name: str, user_attrs: Mapping[str, Any]) -> PhaseRecord:
        """Parse a phase study's name and user attributes; :class:`SchemaError` if they break the schema."""
        parsed = parse_study_name(name)
        if parsed is None:
            raise SchemaError(f"study {name!r} is not a phase study (<landscape>/phase-<i>)")
        landscape, phase = parsed
        attrs = dict(user_attrs)
        version = attrs.get(StudyAttr.SCHEMA_VERSION)
        if version is not None and (not is_int(version) or version > SCHEMA_VERSION):
            raise SchemaError(
                f"study {name!r} has schema version {version!r}; this gcrl-hpo reads version {SCHEMA_VERSION}. "
                "Fix: upgrade gcrl-hpo"
            )
        for key in (StudyAttr.LANDSCAPE, StudyAttr.PHASE):
            stored = attrs.get(key)
            expected = landscape if key == StudyAttr.LANDSCAPE else phase
            if stored is not None and stored != expected:
                raise SchemaError(f"study {name!r} has {key}={stored!r}, but its name says {expected!r}")
        for key, value in attrs.items():
            if key in STUDY_ATTRS and key != StudyAttr.SCHEMA_VERSION:
                try:
                    check_study_attr(key, value)
                except SchemaError as err:
                    raise SchemaError(f"study {name!r}: {err}") from None
        steps = attrs.get(StudyAttr.PHASE_STEPS)
        lineage = attrs.get(StudyAttr.LINEAGE)
        best = attrs.get(StudyAttr.BEST)
        return cls(
            study_name=name,
            landscape=landscape,
            phase=phase,
            schema_version=version,
            num_phases=attrs.get(StudyAttr.NUM_PHASES),
            spec=attrs.get(StudyAttr.SPEC),
            agent_config=attrs.get(StudyAttr.AGENT_CONFIG),
            design=attrs.get(StudyAttr.DESIGN),
            phase_steps=tuple(steps) if steps is not None else None,
            start_step=attrs.get(StudyAttr.START_STEP),
            end_step=attrs.get(StudyAttr.END_STEP),
            lineage=Lineage.from_dict(lineage) if lineage is not None else None,
            best=BestTrial.from_dict(best) if best is not None else None,
            status=attrs.get(StudyAttr.STATUS),
            user_attrs=attrs,
        )


@dataclass(frozen=True)
class LandscapeRecord:
    """A landscape as the storage holds it: its phase studies found so far, in phase order."""

    name: str
    phases: tuple[PhaseRecord, ...]

    @property
    def spec(self) -> dict[str, Any] | None:
        """The spec dict (``LandscapeSpec.to_dict()``) of the first phase that carries one."""
        return next((p.spec for p in self.phases if p.spec is not None), None)

    @property
    def num_phases(self) -> int | None:
        """P, as recorded on the phase studies."""
        return next((p.num_phases for p in self.phases if p.num_phases is not None), None)

    @property
    def complete(self) -> bool:
        """Every one of the P phases exists and is complete."""
        return (
            self.num_phases is not None
            and len(self.phases) == self.num_phases
            and all(phase.complete for phase in self.phases)
        )

    def phase(self, index: int) -> PhaseRecord:
        """Phase ``index`` (1-based); :class:`LandscapeNotFoundError` if the storage has no such phase study."""
        for record in self.phases:
            if record.phase == index:
                return record
        have = [p.phase for p in self.phases]
        raise LandscapeNotFoundError(f"landscape {self.name!r} has no phase {index} in the storage (phases: {have})")


def list_landscapes(storage: BaseStorage) -> list[str]:
    """The names of the landscapes with at least one phase study in the storage, sorted."""
    names = {parsed[0] for study in storage.get_all_studies() if (parsed := parse_study_name(study.study_name))}
    return sorted(names)


def read_landscape(storage: BaseStorage, name: str) -> LandscapeRecord:
    """Every phase study of landscape ``name`` with its attributes, typed.

    Raises :class:`LandscapeNotFoundError` (listing the landscapes the storage holds) if there is none.
    """
    phases = []
    others = set()
    for study in storage.get_all_studies():
        parsed = parse_study_name(study.study_name)
        if parsed is None:
            continue
        if parsed[0] != name:
            others.add(parsed[0])
            continue
        phases.append(PhaseRecord.from_study(study.study_name, study.user_attrs))
    if not phases:
        have = ", ".join(sorted(others)) or "none"
        raise LandscapeNotFoundError(
            f"no landscape named {name!r} in this storage (landscapes: {have}). Fix: check the name, or pass the "
            "--storage the landscape was created in (or set GCRL_HPO_STORAGE)"
        )
    return LandscapeRecord(name=name, phases=tuple(sorted(phases, key=lambda p: p.phase)))


def read_phase(storage: BaseStorage, landscape: str, phase: int) -> PhaseRecord:
    """The record of one phase study (see :func:`read_landscape`)."""
    return read_landscape(storage, landscape).phase(phase)


# ---------------------------------------------------------------------------------------------------------------------
# Trials


@dataclass(frozen=True)
class TrialRecord:
    """One trial of a phase study, typed. Result fields are empty tuples until the trial has results.

    ``params`` holds every axis of the trial's configuration (``learning_rate``, ``awr_temperature`` and any extra
    axes; ints for int axes), ``learning_rate`` / ``awr_temperature`` repeat η and α.
    ``diverged_at[k]`` is the step at which seed k diverged, or ``None``. ``retried_from`` is the number of the trial
    this one is a retry copy of (Optuna's retry callback), ``released_from`` the number of the trial released into
    it; ``released`` tells that this (FAIL) trial was given back by its worker.
    """

    number: int
    trial_id: int
    state: str
    config_index: int | None
    learning_rate: float | None
    awr_temperature: float | None
    value: float | None
    seeds: tuple[int, ...] = ()
    success: tuple[float, ...] = ()
    r_dist: tuple[float, ...] = ()
    diverged: tuple[bool, ...] = ()
    diverged_at: tuple[int | None, ...] = ()
    steps: tuple[int, ...] = ()
    train_seconds: tuple[float, ...] = ()
    eval_seconds: tuple[float, ...] = ()
    diagnostics_seconds: tuple[float, ...] = ()
    batch_members: int | None = None
    checkpoints: tuple[CheckpointRef, ...] = ()
    diagnostics: dict[str, tuple[float, ...]] = field(default_factory=dict)
    diagnostics_artifact: dict[str, str] | None = None
    curves_artifact: dict[str, str] | None = None
    worker: str | None = None
    retried_from: int | None = None
    released_from: int | None = None
    released: bool = False
    params: dict[str, float] = field(default_factory=dict)

    @property
    def mean_r_dist(self) -> float | None:
        return float(sum(self.r_dist) / len(self.r_dist)) if self.r_dist else None

    def checkpoint(self, seed: int) -> CheckpointRef:
        """The checkpoint of ``seed``; :class:`SchemaError` if the trial has none."""
        for ref in self.checkpoints:
            if ref.seed == seed:
                return ref
        seeds = [ref.seed for ref in self.checkpoints]
        raise SchemaError(f"trial {self.number} has no checkpoint of seed {seed} (checkpoints of seeds {seeds})")


def _diverged_at(value: Any) -> int | None:
    if value is None:
        return None
    step = int(value)
    return None if step < 0 else step


def _artifact_ref(value: Any, where: str, key: str) -> dict[str, str] | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or not {"artifact_id", "sha256"} <= set(value):
        raise SchemaError(f"{where}: {key}={value!r} must be {{artifact_id, sha256}}")
    return {"artifact_id": str(value["artifact_id"]), "sha256": str(value["sha256"])}


def _param_value(value: Any) -> float | int:
    return value if is_int(value) else float(value)


def trial_record(trial: FrozenTrial) -> TrialRecord:
    """A trial's params and user attributes as a :class:`TrialRecord`.

    A COMPLETE trial must carry ``config_index``, ``seeds`` and every per-seed list with one value per seed, else
    :class:`SchemaError` names the trial and the key. Params are read from the trial, or (a trial enqueued with
    ``study.enqueue_trial`` and not yet suggested) from its ``fixed_params``.
    """
    attrs = trial.user_attrs
    complete = trial.state == TrialState.COMPLETE
    where = f"trial {trial.number} ({trial.state.name})"
    all_params, params = _trial_params(trial)
    config_index, seeds = _checked_identity(attrs, complete, where)
    per_seed = _per_seed_values(attrs, seeds, where)
    diagnostics = _diagnostics(attrs, where)
    released_from = trial.system_attrs.get(RELEASED_FROM_ATTR)
    return TrialRecord(
        number=trial.number,
        trial_id=storage_trial_id(trial),
        state=trial.state.name,
        config_index=config_index,
        learning_rate=None if params["learning_rate"] is None else float(params["learning_rate"]),
        awr_temperature=None if params["awr_temperature"] is None else float(params["awr_temperature"]),
        value=trial.value if complete else None,
        seeds=tuple(seeds or ()),
        checkpoints=checkpoint_refs(attrs.get(TrialAttr.CHECKPOINTS), where),
        diagnostics=diagnostics,
        diagnostics_artifact=_artifact_ref(attrs.get(TrialAttr.DIAGNOSTICS_ARTIFACT), where, "diagnostics_artifact"),
        curves_artifact=_artifact_ref(attrs.get(TrialAttr.CURVES_ARTIFACT), where, "curves_artifact"),
        worker=attrs.get(TrialAttr.WORKER),
        batch_members=attrs.get(TrialAttr.BATCH_MEMBERS),
        retried_from=trial.system_attrs.get("failed_trial"),
        released_from=None if released_from is None else int(released_from),
        released=TrialAttr.RELEASED in attrs,
        params=all_params,
        **per_seed,
    )


_PER_SEED_CONVERTERS = {
    TrialAttr.SUCCESS: float_or_nan,
    TrialAttr.R_DIST: float_or_nan,
    TrialAttr.DIVERGED: bool,
    TrialAttr.DIVERGED_AT: _diverged_at,
    TrialAttr.STEPS: int,
    TrialAttr.TRAIN_SECONDS: float_or_nan,
    TrialAttr.EVAL_SECONDS: float_or_nan,
    TrialAttr.DIAGNOSTICS_SECONDS: float_or_nan,
}


def _trial_params(trial: FrozenTrial) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every param of the trial (or of its ``fixed_params``, enqueued and not yet suggested), the plane's first,
    and the plane's alone (``None`` where absent)."""
    fixed = trial.system_attrs.get("fixed_params") or {}
    merged = {**fixed, **trial.params}
    names = [*(n for n in PARAM_NAMES if n in merged), *(n for n in merged if n not in PARAM_NAMES)]
    all_params = {name: _param_value(merged[name]) for name in names}
    return all_params, {name: all_params.get(name) for name in PARAM_NAMES}


def _checked_identity(attrs: Mapping[str, Any], complete: bool, where: str) -> tuple[Any, Any]:
    """``(config_index, seeds)``, checked; a COMPLETE trial must carry them and every required per-seed list."""
    config_index = attrs.get(TrialAttr.CONFIG_INDEX)
    seeds = attrs.get(TrialAttr.SEEDS)
    if complete:
        required = (TrialAttr.CONFIG_INDEX, TrialAttr.SEEDS, *PER_SEED_ATTRS)
        missing = [key for key in required if key not in attrs and key not in OPTIONAL_PER_SEED_ATTRS]
        if missing:
            raise SchemaError(f"{where} lacks the user attribute(s) {missing}")
    if config_index is not None and (not is_int(config_index) or config_index < 0):
        raise SchemaError(f"{where}: config_index={config_index!r} must be an integer ≥ 0")
    if seeds is not None and (not isinstance(seeds, list) or not all(is_int(s) for s in seeds)):
        raise SchemaError(f"{where}: seeds={seeds!r} must be a list of integers")
    return config_index, seeds


def _per_seed_values(attrs: Mapping[str, Any], seeds: list | None, where: str) -> dict[str, tuple[Any, ...]]:
    """Each per-seed list, converted (``()`` where absent); one value per seed, else :class:`SchemaError`."""
    per_seed: dict[str, tuple[Any, ...]] = {}
    for key, convert in _PER_SEED_CONVERTERS.items():
        value = attrs.get(key)
        if value is None:
            per_seed[key] = ()
            continue
        if not isinstance(value, list) or (seeds is not None and len(value) != len(seeds)):
            raise SchemaError(f"{where}: {key}={value!r} must be a list with one value per seed (seeds {seeds})")
        try:
            per_seed[key] = tuple(convert(v) for v in value)
        except (TypeError, ValueError) as err:
            raise SchemaError(f"{where}: {key}={value!r}: {err}") from None
    return per_seed


def _diagnostics(attrs: Mapping[str, Any], where: str) -> dict[str, tuple[float, ...]]:
    """The ``diagnostics`` attribute as ``{name: per-seed floats}``."""
    raw = attrs.get(TrialAttr.DIAGNOSTICS) or {}
    if not isinstance(raw, Mapping):
        raise SchemaError(f"{where}: diagnostics={raw!r} must be a dict of per-seed lists")
    try:
        return {str(k): tuple(float_or_nan(v) for v in values) for k, values in raw.items()}
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{where}: diagnostics: {err}") from None


def completed_trials_by_config(trials: Iterable[FrozenTrial], where: str, strict: bool) -> dict[int, FrozenTrial]:
    """``{config_index: the earliest COMPLETE trial}`` of ``trials`` (``where`` names them in errors); more than one
    COMPLETE trial of a configuration raises :class:`DuplicateResultError`, or with ``strict=False`` warns."""
    by_config: dict[int, list[FrozenTrial]] = {}
    for trial in sorted(trials, key=lambda t: t.number):
        if trial.state != TrialState.COMPLETE:
            continue
        index = trial.user_attrs.get(TrialAttr.CONFIG_INDEX)
        if not is_int(index):
            raise SchemaError(f"{where}: COMPLETE trial {trial.number} has no integer config_index ({index!r})")
        by_config.setdefault(index, []).append(trial)
    duplicates = {index: [t.number for t in ts] for index, ts in by_config.items() if len(ts) > 1}
    if duplicates:
        text = "; ".join(f"config {i}: trials {numbers}" for i, numbers in sorted(duplicates.items()))
        message = f"{where} holds more than one COMPLETE trial per configuration ({text})"
        if strict:
            raise DuplicateResultError(
                f"{message}. A configuration counts once per phase; the earliest is the result (strict=False reads "
                "it and warns)"
            )
        warnings.warn(f"{message}; using the earliest of each", stacklevel=3)
    return {index: ts[0] for index, ts in sorted(by_config.items())}


def completed_configs(study: optuna.Study, strict: bool = True) -> dict[int, FrozenTrial]:
    """``{config_index: the COMPLETE trial}`` of a phase study: its results, one per configuration.

    FAIL trials (stale, released, crashed) are history and ignored. If the storage holds two COMPLETE trials of one
    configuration, :class:`DuplicateResultError` names them (``strict=False``: the earliest counts, with a warning).
    """
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return completed_trials_by_config(trials, f"study {study.study_name!r}", strict)


def missing_configs(study: optuna.Study, config_indices: Iterable[int]) -> list[int]:
    """The configurations (of ``config_indices``) with no COMPLETE, RUNNING or WAITING trial: lost from the queue
    (e.g. a worker died while releasing) or retried ``max_retry`` times; the phase manager re-enqueues them."""
    states = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
    present = {t.user_attrs.get(TrialAttr.CONFIG_INDEX) for t in study.get_trials(deepcopy=False, states=states)}
    return sorted(set(config_indices) - present)
