"""The schema of what a landscape keeps in the Optuna storage, and the typed helpers that write and read it.

Everything is written down in ``storage/SCHEMA.md``; this module is its code: the attribute keys as constants, small
dataclasses for the structured values, writers that refuse unknown keys and malformed values, and the readers analysis
uses (:func:`read_landscape`, :func:`list_landscapes`, :func:`completed_configs`; as pandas frames:
:mod:`gcrl_hpo.storage.frames`). Nothing outside ``gcrl_hpo.storage`` should read study or trial attributes by string.

The storage layer knows nothing of specs, agents or designs as Python objects (the data flows landscape → storage):
they are stored and returned as the JSON-able dicts of their ``to_dict()`` methods.
"""

from __future__ import annotations

import json
import os
import re
import socket
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.storage.rdb import RELEASED_ATTR, RELEASED_FROM_ATTR
from gcrl_hpo.storage.urls import StorageError

__all__ = [
    "CARRIED_ATTRS",
    "CONFIG_ATTRS",
    "PARAM_NAMES",
    "PER_SEED_ATTRS",
    "RESULT_ATTRS",
    "SCHEMA_VERSION",
    "STATUSES",
    "STATUS_COMPLETE",
    "STATUS_RUNNING",
    "STUDY_ATTRS",
    "TRIAL_ATTRS",
    "BestTrial",
    "CheckpointRef",
    "DuplicateResultError",
    "LandscapeNotFoundError",
    "LandscapeRecord",
    "Lineage",
    "PhaseRecord",
    "SchemaError",
    "StudyAttr",
    "TrialAttr",
    "TrialRecord",
    "checkpoint_filename",
    "completed_trials_by_config",
    "completed_configs",
    "diagnostics_filename",
    "enqueue_config",
    "list_landscapes",
    "missing_configs",
    "param_distributions",
    "parse_study_name",
    "read_landscape",
    "read_phase",
    "snapshot_filename",
    "study_name",
    "trial_record",
    "trial_value",
    "worker_id",
    "write_study_attrs",
    "write_trial_attrs",
]

#: Version of this schema, stored on every phase study; readers refuse a newer one.
SCHEMA_VERSION = 1

#: The Optuna params every landscape has (the design's first two coordinates): η and α. A d-dimensional landscape's
#: further params are its extra axes, named as in its spec's ``search_space`` (SCHEMA.md, "Trials").
PARAM_NAMES: tuple[str, str] = ("learning_rate", "awr_temperature")

STATUS_RUNNING = "running"
STATUS_COMPLETE = "complete"
#: Values of the study attribute ``status``.
STATUSES: tuple[str, ...] = (STATUS_RUNNING, STATUS_COMPLETE)

_LANDSCAPE_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
_STUDY_NAME = re.compile(rf"^(?P<landscape>{_LANDSCAPE_NAME})/phase-(?P<phase>[1-9][0-9]*)$")


class SchemaError(StorageError, ValueError):
    """A value does not follow the storage schema (writing), or the storage holds something that does not (reading)."""


class LandscapeNotFoundError(StorageError):
    """The storage holds no phase study of the named landscape; the message lists the landscapes it does hold."""


class DuplicateResultError(SchemaError):
    """A phase holds more than one COMPLETE trial for one configuration (a configuration counts exactly once)."""


class StudyAttr:
    """Keys of the study user attributes every phase study ``<landscape>/phase-<i>`` carries."""

    SCHEMA_VERSION = "gcrl_hpo.schema_version"
    LANDSCAPE = "landscape"
    PHASE = "phase"
    NUM_PHASES = "num_phases"
    SPEC = "spec"
    AGENT_CONFIG = "agent_config"
    DESIGN = "design"
    PHASE_STEPS = "phase_steps"
    START_STEP = "start_step"
    END_STEP = "end_step"
    LINEAGE = "lineage"
    BEST = "best"
    STATUS = "status"
    LANDSCAPE_METRICS = "landscape_metrics"
    RECOMPUTED_DIAGNOSTICS = "diagnostics_recomputed"
    DATASET_FINGERPRINT = "dataset_fingerprint"


class TrialAttr:
    """Keys of the trial user attributes of a phase study's trials."""

    CONFIG_INDEX = "config_index"
    SEEDS = "seeds"
    SUCCESS = "success"
    R_DIST = "r_dist"
    DIVERGED = "diverged"
    DIVERGED_AT = "diverged_at"
    STEPS = "steps"
    TRAIN_SECONDS = "train_seconds"
    EVAL_SECONDS = "eval_seconds"
    CHECKPOINTS = "checkpoints"
    DIAGNOSTICS = "diagnostics"
    DIAGNOSTICS_ARTIFACT = "diagnostics_artifact"
    WORKER = "worker"
    RELEASED = RELEASED_ATTR
    SNAPSHOT = "snapshot"
    RESUMED_FROM = "resumed_from"
    START_FROM = "start_from"


#: Every study user attribute of the schema.
STUDY_ATTRS: tuple[str, ...] = tuple(v for k, v in vars(StudyAttr).items() if k.isupper())
#: Trial attributes set when a configuration is enqueued (and carried to retry and release copies).
CONFIG_ATTRS: tuple[str, ...] = (TrialAttr.CONFIG_INDEX, TrialAttr.SEEDS, TrialAttr.START_FROM)
#: Trial attributes holding one value per seed, in the order of ``seeds``.
PER_SEED_ATTRS: tuple[str, ...] = (
    TrialAttr.SUCCESS,
    TrialAttr.R_DIST,
    TrialAttr.DIVERGED,
    TrialAttr.DIVERGED_AT,
    TrialAttr.STEPS,
    TrialAttr.TRAIN_SECONDS,
    TrialAttr.EVAL_SECONDS,
)
#: Trial attributes a trial gains while it runs that are carried to its retry or release copy: the latest training
#: snapshot, which the copy resumes from.
CARRIED_ATTRS: tuple[str, ...] = (TrialAttr.SNAPSHOT,)
#: Trial attributes a trial gains while it runs (never carried to a retry or release copy).
RESULT_ATTRS: tuple[str, ...] = (
    *PER_SEED_ATTRS,
    TrialAttr.CHECKPOINTS,
    TrialAttr.DIAGNOSTICS,
    TrialAttr.DIAGNOSTICS_ARTIFACT,
    TrialAttr.WORKER,
    TrialAttr.RELEASED,
    TrialAttr.RESUMED_FROM,
)
#: Every trial user attribute of the schema.
TRIAL_ATTRS: tuple[str, ...] = (*CONFIG_ATTRS, *CARRIED_ATTRS, *RESULT_ATTRS)


# ---------------------------------------------------------------------------------------------------------------------
# Names


def study_name(landscape: str, phase: int) -> str:
    """The study of phase ``phase`` (1-based) of ``landscape``: ``<landscape>/phase-<i>``."""
    if not isinstance(landscape, str) or not re.fullmatch(_LANDSCAPE_NAME, landscape):
        raise SchemaError(
            f"landscape name {landscape!r}: must be letters, digits, '-', '_' and '.', starting with a letter or digit"
        )
    if not isinstance(phase, int) or isinstance(phase, bool) or phase < 1:
        raise SchemaError(f"phase {phase!r}: must be an integer ≥ 1 (phases are 1-based)")
    return f"{landscape}/phase-{phase}"


def parse_study_name(name: str) -> tuple[str, int] | None:
    """``(landscape, phase)`` for a phase study name ``<landscape>/phase-<i>``; ``None`` for any other study."""
    match = _STUDY_NAME.match(name)
    if match is None:
        return None
    return match.group("landscape"), int(match.group("phase"))


def checkpoint_filename(landscape: str, phase: int, config_index: int, seed: int) -> str:
    """The file name a member checkpoint artifact is uploaded under (what the dashboard lists)."""
    return f"{landscape}_phase-{phase}_config-{config_index}_seed-{seed}.safetensors"


def diagnostics_filename(landscape: str, phase: int, config_index: int) -> str:
    """The file name a trial's raw diagnostic arrays are uploaded under (one ``.npz`` per trial, all its seeds)."""
    return f"{landscape}_phase-{phase}_config-{config_index}_diagnostics.npz"


def snapshot_filename(landscape: str, phase: int, config_index: int, step: int) -> str:
    """The file name a trial's training snapshot at phase step ``step`` is uploaded under."""
    return f"{landscape}_phase-{phase}_config-{config_index}_snapshot-step-{step}.safetensors"


def worker_id() -> str:
    """This process as the trial attribute ``worker``: ``<host>:<pid>``."""
    return f"{socket.gethostname()}:{os.getpid()}"


def param_distributions(search_space: Mapping[str, Any]) -> dict[str, BaseDistribution]:
    """The trials' Optuna distributions from a spec's ``search_space`` dict (``{name: {low, high, log[, type,
    step]}}``): every stored axis, η and α first (both required), then the others in stored order. An axis with
    ``type = "int"`` is an ``IntDistribution(low, high, log, step)`` (step 1 when absent), every other a
    ``FloatDistribution(low, high, log)``."""
    if not isinstance(search_space, Mapping):
        raise SchemaError(f"search_space={search_space!r}: must be a dict {{name: {{low, high, log}}}}")
    for name in PARAM_NAMES:
        if name not in search_space:
            raise SchemaError(f"search_space.{name}: missing (η and α are always axes; expected {{low, high, log}})")
    names = [*PARAM_NAMES, *(name for name in search_space if name not in PARAM_NAMES)]
    out: dict[str, BaseDistribution] = {}
    for name in names:
        try:
            dim = search_space[name]
            kind = dim.get("type", "float")
            log = bool(dim.get("log", False))
            if kind == "int":
                low, high, step = dim["low"], dim["high"], dim.get("step") or 1
                if not all(_is_int(v) for v in (low, high, step)):
                    raise ValueError(f"an int axis needs integer low, high and step, got {low!r}, {high!r}, {step!r}")
                out[name] = IntDistribution(low, high, log=log, step=step)
            elif kind == "float":
                out[name] = FloatDistribution(float(dim["low"]), float(dim["high"]), log=log)
            else:
                raise ValueError(f"type {kind!r} is not 'float' or 'int'")
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise SchemaError(f"search_space.{name}: {err!s} (expected {{low, high, log[, type, step]}})") from None
    return out


# ---------------------------------------------------------------------------------------------------------------------
# Structured values


@dataclass(frozen=True)
class CheckpointRef:
    """One member checkpoint in the artifact store: the seed it belongs to, its artifact id and the bytes' sha256."""

    seed: int
    artifact_id: str
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "artifact_id": self.artifact_id, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CheckpointRef:
        try:
            return cls(seed=int(data["seed"]), artifact_id=str(data["artifact_id"]), sha256=str(data["sha256"]))
        except (KeyError, TypeError, ValueError) as err:
            raise SchemaError(f"checkpoint reference {data!r}: needs seed, artifact_id and sha256 ({err})") from None


def _checkpoints(value: Any, where: str) -> tuple[CheckpointRef, ...]:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise SchemaError(f"{where}: checkpoints must be a list of {{seed, artifact_id, sha256}}, got {value!r}")
    return tuple(v if isinstance(v, CheckpointRef) else CheckpointRef.from_dict(v) for v in value)


@dataclass(frozen=True)
class Lineage:
    """Where phase i > 1 starts: seed s of every configuration continues seed s of trial ``trial_number``
    (configuration ``config_index``) of phase ``from_phase`` = i − 1."""

    from_phase: int
    trial_number: int
    config_index: int
    checkpoints: tuple[CheckpointRef, ...] = ()

    def checkpoint(self, seed: int) -> CheckpointRef:
        """The start checkpoint of ``seed``; :class:`SchemaError` if the lineage has none."""
        for ref in self.checkpoints:
            if ref.seed == seed:
                return ref
        seeds = [ref.seed for ref in self.checkpoints]
        raise SchemaError(
            f"lineage (phase {self.from_phase}, trial {self.trial_number}) has no checkpoint of seed {seed} ({seeds})"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "from_phase": self.from_phase,
            "trial_number": self.trial_number,
            "config_index": self.config_index,
            "checkpoints": [ref.to_dict() for ref in self.checkpoints],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Lineage:
        try:
            return cls(
                from_phase=int(data["from_phase"]),
                trial_number=int(data["trial_number"]),
                config_index=int(data["config_index"]),
                checkpoints=_checkpoints(data.get("checkpoints"), "lineage"),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SchemaError(f"lineage {data!r}: needs from_phase, trial_number, config_index ({err})") from None


@dataclass(frozen=True)
class BestTrial:
    """The best trial of a complete phase (highest mean success; ties by mean R_dist, then config index)."""

    trial_number: int
    config_index: int
    value: float
    r_dist: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "trial_number": self.trial_number,
            "config_index": self.config_index,
            "value": self.value,
            "r_dist": self.r_dist,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BestTrial:
        try:
            return cls(
                trial_number=int(data["trial_number"]),
                config_index=int(data["config_index"]),
                value=float(data["value"]),
                r_dist=float(data["r_dist"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SchemaError(f"best {data!r}: needs trial_number, config_index, value, r_dist ({err})") from None


# ---------------------------------------------------------------------------------------------------------------------
# Writing


def _json_value(value: Any) -> Any:
    if hasattr(value, "to_dict") and callable(value.to_dict):
        value = value.to_dict()
    if isinstance(value, Mapping):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy / torch scalars
        return value.item()
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_study_attr(key: str, value: Any) -> None:
    def fail(rule: str) -> SchemaError:
        return SchemaError(f"study attribute {key}={value!r}: {rule}")

    if key == StudyAttr.LANDSCAPE:
        if not isinstance(value, str) or not re.fullmatch(_LANDSCAPE_NAME, value):
            raise fail("must be a landscape name (letters, digits, '-', '_', '.')")
    elif key in (StudyAttr.PHASE, StudyAttr.NUM_PHASES):
        if not _is_int(value) or value < 1:
            raise fail("must be an integer ≥ 1")
    elif key in (StudyAttr.START_STEP, StudyAttr.END_STEP):
        if not _is_int(value) or value < 0:
            raise fail("must be an integer ≥ 0")
    elif key in (StudyAttr.SPEC, StudyAttr.AGENT_CONFIG):
        if not isinstance(value, Mapping):
            raise fail("must be a dict (the object's to_dict())")
    elif key == StudyAttr.DESIGN:
        needed = {"index", "unit", "learning_rate", "awr_temperature"}
        if not isinstance(value, list) or not all(isinstance(p, Mapping) and needed <= set(p) for p in value):
            raise fail(f"must be a list of design points with keys {sorted(needed)}")
    elif key == StudyAttr.PHASE_STEPS:
        if not isinstance(value, list) or not value or not all(_is_int(v) and v >= 1 for v in value):
            raise fail("must be a non-empty list of positive integers")
        if any(b <= a for a, b in zip(value, value[1:], strict=False)):
            raise fail("must be strictly increasing")
    elif key == StudyAttr.DATASET_FINGERPRINT:
        splits_ok = isinstance(value, Mapping) and all(
            isinstance(value.get(split), Mapping) and {"file", "sha256"} <= set(value[split])
            for split in ("train", "val")
        )
        if not splits_ok or not isinstance(value.get("algorithm"), str):
            raise fail("must be {algorithm, train: {file, sha256}, val: {file, sha256}}")
    elif key == StudyAttr.LINEAGE:
        if value is not None:
            Lineage.from_dict(value)
    elif key == StudyAttr.BEST:
        if value is not None:
            BestTrial.from_dict(value)
    elif key == StudyAttr.STATUS:
        if value not in STATUSES:
            raise fail(f"must be one of {', '.join(STATUSES)}")
    elif key == StudyAttr.RECOMPUTED_DIAGNOSTICS:
        if value is not None:
            recomputed_diagnostics(value)


def recomputed_diagnostics(value: Any) -> dict[int, dict[str, Any]]:
    """``{config_index: {trial_number, diagnostics, artifact}}`` of a ``diagnostics_recomputed`` attribute (written
    by ``gcrl-hpo diagnose``), the diagnostics as per-seed float tuples (``null`` → NaN, as in :func:`trial_record`);
    :class:`SchemaError` if it is malformed."""
    where = f"study attribute {StudyAttr.RECOMPUTED_DIAGNOSTICS}"
    if not isinstance(value, Mapping) or not isinstance(value.get("settings"), Mapping):
        raise SchemaError(f"{where}: must be a dict with 'settings' and 'configs'")
    configs = value.get("configs")
    if not isinstance(configs, Mapping):
        raise SchemaError(f"{where}: 'configs' must be a dict {{config_index: entry}}")
    out = {}
    for key, entry in configs.items():
        if not str(key).isdigit() or not isinstance(entry, Mapping):
            raise SchemaError(f"{where}: configs[{key!r}] must be an entry of a configuration index")
        number, diagnostics = entry.get("trial_number"), entry.get("diagnostics")
        artifact = entry.get("artifact")
        if not _is_int(number) or not isinstance(diagnostics, Mapping):
            raise SchemaError(f"{where}: configs[{key!r}] needs an integer trial_number and a diagnostics dict")
        if not all(isinstance(v, list) for v in diagnostics.values()):
            raise SchemaError(f"{where}: configs[{key!r}].diagnostics must be per-seed lists")
        if artifact is not None and (
            not isinstance(artifact, Mapping) or not {"artifact_id", "sha256"} <= set(artifact)
        ):
            raise SchemaError(f"{where}: configs[{key!r}].artifact must be {{artifact_id, sha256}}")
        try:
            values = {str(k): tuple(_float(v) for v in vs) for k, vs in diagnostics.items()}
        except (TypeError, ValueError) as err:
            raise SchemaError(f"{where}: configs[{key!r}].diagnostics: {err}") from None
        out[int(key)] = {**entry, "diagnostics": values}
    return out


def _check_json(where: str, value: Any) -> None:
    try:
        json.dumps(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{where}: not JSON-serialisable ({err})") from None


def write_study_attrs(study: optuna.Study, **attrs: Any) -> None:
    """Set phase-study user attributes (keyword names are the :class:`StudyAttr` keys, e.g. ``phase_steps=[...]``).

    Values may be the schema's dataclasses (:class:`Lineage`, :class:`BestTrial`) or anything with ``to_dict()``;
    tuples become lists. Unknown keys and malformed values raise :class:`SchemaError` before anything is written. The
    schema version is written too.
    """
    allowed = set(STUDY_ATTRS) - {StudyAttr.SCHEMA_VERSION}
    unknown = sorted(set(attrs) - allowed)
    if unknown:
        raise SchemaError(f"unknown study attribute(s) {unknown}; the schema's are {sorted(allowed)}")
    values = {key: _json_value(value) for key, value in attrs.items()}
    for key, value in values.items():
        _check_study_attr(key, value)
        _check_json(f"study attribute {key}", value)
    study.set_user_attr(StudyAttr.SCHEMA_VERSION, SCHEMA_VERSION)
    for key, value in values.items():
        study.set_user_attr(key, value)


def _check_trial_attrs(values: Mapping[str, Any], seeds: Sequence[int] | None) -> None:
    for key, value in values.items():
        where = f"trial attribute {key}={value!r}"
        if key == TrialAttr.CONFIG_INDEX and (not _is_int(value) or value < 0):
            raise SchemaError(f"{where}: must be an integer ≥ 0 (the design point's index)")
        if key == TrialAttr.SEEDS and (not isinstance(value, list) or not value or not all(_is_int(s) for s in value)):
            raise SchemaError(f"{where}: must be a non-empty list of integer seeds")
        if key in PER_SEED_ATTRS:
            if not isinstance(value, list):
                raise SchemaError(f"{where}: must be a list with one value per seed")
            if seeds is not None and len(value) != len(seeds):
                raise SchemaError(f"{where}: has {len(value)} values for {len(seeds)} seeds {list(seeds)}")
        if key == TrialAttr.CHECKPOINTS:
            _checkpoints(value, "trial attribute checkpoints")
        if key == TrialAttr.START_FROM:
            if not isinstance(value, Mapping) or not {"from_phase", "trial_number", "config_index"} <= set(value):
                raise SchemaError(f"{where}: must be {{from_phase, trial_number, config_index, checkpoints}}")
            _checkpoints(value.get("checkpoints"), "trial attribute start_from.checkpoints")
        if key == TrialAttr.DIAGNOSTICS and (
            not isinstance(value, Mapping) or not all(isinstance(v, list) for v in value.values())
        ):
            raise SchemaError(f"{where}: must be a dict of per-seed lists ({{name: [value per seed]}})")
        if key == TrialAttr.DIAGNOSTICS_ARTIFACT and (
            not isinstance(value, Mapping)
            or set(value) != {"artifact_id", "sha256"}
            or not all(isinstance(v, str) and v for v in value.values())
        ):
            raise SchemaError(f"{where}: must be {{artifact_id, sha256}} (two non-empty strings)")
        if key == TrialAttr.WORKER and not isinstance(value, str):
            raise SchemaError(f"{where}: must be a string <host>:<pid>")
        if key == TrialAttr.SNAPSHOT and not (
            isinstance(value, Mapping)
            and all(isinstance(value.get(k), str) and value[k] for k in ("artifact_id", "sha256"))
            and all(_is_int(value.get(k)) and value[k] >= 0 for k in ("step", "trial_number"))
        ):
            raise SchemaError(f"{where}: must be {{artifact_id, sha256, step, trial_number, ...}}")
        if key == TrialAttr.RESUMED_FROM and not (
            isinstance(value, Mapping)
            and all(_is_int(value.get(k)) and value[k] >= 0 for k in ("trial_number", "step"))
        ):
            raise SchemaError(f"{where}: must be {{trial_number, step, ...}}")
        _check_json(f"trial attribute {key}", value)


def write_trial_attrs(storage: BaseStorage, trial_id: int, **attrs: Any) -> None:
    """Set trial user attributes of an unfinished trial (keyword names are the :class:`TrialAttr` keys).

    Per-seed lists must have one value per seed (the ``seeds`` given here, or else the trial's). Write the results
    and then complete the trial with its value :func:`trial_value` (``storage.set_trial_state_values(trial_id,
    TrialState.COMPLETE, [value])``): a trial's results are read only once it is COMPLETE.
    """
    allowed = set(TRIAL_ATTRS) - {TrialAttr.RELEASED}
    unknown = sorted(set(attrs) - allowed)
    if unknown:
        raise SchemaError(f"unknown trial attribute(s) {unknown}; the schema's are {sorted(allowed)}")
    values = {key: _json_value(value) for key, value in attrs.items()}
    seeds = values.get(TrialAttr.SEEDS)
    if seeds is None and any(key in PER_SEED_ATTRS for key in values):
        seeds = storage.get_trial_user_attrs(trial_id).get(TrialAttr.SEEDS)
    _check_trial_attrs(values, seeds if isinstance(seeds, list) else None)
    for key, value in values.items():
        storage.set_trial_user_attr(trial_id, key, value)


def trial_value(success: Sequence[float]) -> float:
    """A trial's value S̄_t(λ): the mean success over its seeds."""
    if not success:
        raise SchemaError("a trial's value needs at least one seed's success")
    return float(sum(float(s) for s in success) / len(success))


def enqueue_config(
    study: optuna.Study,
    config_index: int,
    params: Mapping[str, float | int],
    distributions: Mapping[str, BaseDistribution],
    seeds: Sequence[int],
    start_from: Mapping[str, Any] | None = None,
) -> None:
    """Enqueue configuration ``config_index`` as a WAITING trial carrying its params, distributions and seeds.

    ``start_from`` (``{from_phase, trial_number, config_index, checkpoints}``, a :class:`Lineage` dict): the trial
    continues these checkpoints instead of the phase's lineage (a tuning study's promoted configuration continues its
    own).

    ``params`` and ``distributions`` name the same axes, η and α among them (:func:`param_distributions`); a value
    of an ``IntDistribution`` axis must be an integer.

    Unlike ``study.enqueue_trial`` (which keeps the params in a ``fixed_params`` system attribute until a sampler
    suggests them), the WAITING trial already has its params and distributions, so a worker that claims it directly
    (:func:`~gcrl_hpo.storage.rdb.claim_waiting_trials`) and analysis see them without ``ask()``.
    """
    user_attrs: dict[str, Any] = {TrialAttr.CONFIG_INDEX: config_index, TrialAttr.SEEDS: [int(s) for s in seeds]}
    if start_from is not None:
        user_attrs[TrialAttr.START_FROM] = _json_value(start_from)
    _check_trial_attrs(user_attrs, None)
    if set(params) != set(distributions) or not set(PARAM_NAMES) <= set(params):
        raise SchemaError(
            f"params and distributions must name the same axes, {list(PARAM_NAMES)} among them; got params "
            f"{sorted(params)} and distributions {sorted(distributions)}"
        )
    values: dict[str, float | int] = {}
    for name, distribution in distributions.items():
        value = params[name]
        if isinstance(distribution, IntDistribution):
            if isinstance(value, bool) or float(value) != int(value):
                raise SchemaError(f"configuration {config_index}: {name}={value!r} must be an integer (an int axis)")
            values[name] = int(value)
        else:
            values[name] = float(value)
    try:
        template = optuna.trial.create_trial(
            state=TrialState.WAITING,
            params=values,
            distributions=dict(distributions),
            user_attrs=user_attrs,
        )
    except ValueError as err:
        raise SchemaError(f"configuration {config_index}: {err}") from None
    study.add_trial(template)


# ---------------------------------------------------------------------------------------------------------------------
# Reading: studies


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

    @classmethod
    def from_study(cls, name: str, user_attrs: Mapping[str, Any]) -> PhaseRecord:
        """Parse a phase study's name and user attributes; :class:`SchemaError` if they break the schema."""
        parsed = parse_study_name(name)
        if parsed is None:
            raise SchemaError(f"study {name!r} is not a phase study (<landscape>/phase-<i>)")
        landscape, phase = parsed
        attrs = dict(user_attrs)
        version = attrs.get(StudyAttr.SCHEMA_VERSION)
        if version is not None and (not _is_int(version) or version > SCHEMA_VERSION):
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
                    _check_study_attr(key, value)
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
            f"the storage holds no landscape {name!r} (landscapes there: {have}). Fix: check the name, or pass the "
            "--storage the landscape was created in (or set GCRL_HPO_STORAGE)"
        )
    return LandscapeRecord(name=name, phases=tuple(sorted(phases, key=lambda p: p.phase)))


def read_phase(storage: BaseStorage, landscape: str, phase: int) -> PhaseRecord:
    """The record of one phase study (see :func:`read_landscape`)."""
    return read_landscape(storage, landscape).phase(phase)


# ---------------------------------------------------------------------------------------------------------------------
# Reading: trials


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
    checkpoints: tuple[CheckpointRef, ...] = ()
    diagnostics: dict[str, tuple[float, ...]] = field(default_factory=dict)
    diagnostics_artifact: dict[str, str] | None = None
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


def _float(value: Any) -> float:
    return float("nan") if value is None else float(value)


def _diverged_at(value: Any) -> int | None:
    if value is None:
        return None
    step = int(value)
    return None if step < 0 else step


def _diagnostics_artifact(value: Any, where: str) -> dict[str, str] | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or not {"artifact_id", "sha256"} <= set(value):
        raise SchemaError(f"{where}: diagnostics_artifact={value!r} must be {{artifact_id, sha256}}")
    return {"artifact_id": str(value["artifact_id"]), "sha256": str(value["sha256"])}


def _param_value(value: Any) -> float | int:
    return value if _is_int(value) else float(value)


def trial_record(trial: FrozenTrial) -> TrialRecord:
    """A trial's params and user attributes as a :class:`TrialRecord`.

    A COMPLETE trial must carry ``config_index``, ``seeds`` and every per-seed list with one value per seed, else
    :class:`SchemaError` names the trial and the key. Params are read from the trial, or (a trial enqueued with
    ``study.enqueue_trial`` and not yet suggested) from its ``fixed_params``.
    """
    attrs = trial.user_attrs
    complete = trial.state == TrialState.COMPLETE
    where = f"trial {trial.number} ({trial.state.name})"
    fixed = trial.system_attrs.get("fixed_params") or {}
    merged = {**fixed, **trial.params}
    names = [*(n for n in PARAM_NAMES if n in merged), *(n for n in merged if n not in PARAM_NAMES)]
    all_params = {name: _param_value(merged[name]) for name in names}
    params = {name: all_params.get(name) for name in PARAM_NAMES}
    config_index = attrs.get(TrialAttr.CONFIG_INDEX)
    seeds = attrs.get(TrialAttr.SEEDS)
    if complete:
        missing = [key for key in (TrialAttr.CONFIG_INDEX, TrialAttr.SEEDS, *PER_SEED_ATTRS) if key not in attrs]
        if missing:
            raise SchemaError(f"{where} lacks the user attribute(s) {missing}")
    if config_index is not None and (not _is_int(config_index) or config_index < 0):
        raise SchemaError(f"{where}: config_index={config_index!r} must be an integer ≥ 0")
    if seeds is not None and (not isinstance(seeds, list) or not all(_is_int(s) for s in seeds)):
        raise SchemaError(f"{where}: seeds={seeds!r} must be a list of integers")
    per_seed: dict[str, tuple[Any, ...]] = {}
    converters = {
        TrialAttr.SUCCESS: _float,
        TrialAttr.R_DIST: _float,
        TrialAttr.DIVERGED: bool,
        TrialAttr.DIVERGED_AT: _diverged_at,
        TrialAttr.STEPS: int,
        TrialAttr.TRAIN_SECONDS: _float,
        TrialAttr.EVAL_SECONDS: _float,
    }
    for key, convert in converters.items():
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
    diagnostics_raw = attrs.get(TrialAttr.DIAGNOSTICS) or {}
    if not isinstance(diagnostics_raw, Mapping):
        raise SchemaError(f"{where}: diagnostics={diagnostics_raw!r} must be a dict of per-seed lists")
    try:
        diagnostics = {str(k): tuple(_float(v) for v in values) for k, values in diagnostics_raw.items()}
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{where}: diagnostics: {err}") from None
    released_from = trial.system_attrs.get(RELEASED_FROM_ATTR)
    return TrialRecord(
        number=trial.number,
        trial_id=trial._trial_id,
        state=trial.state.name,
        config_index=config_index,
        learning_rate=None if params["learning_rate"] is None else float(params["learning_rate"]),
        awr_temperature=None if params["awr_temperature"] is None else float(params["awr_temperature"]),
        value=trial.value if complete else None,
        seeds=tuple(seeds or ()),
        checkpoints=_checkpoints(attrs.get(TrialAttr.CHECKPOINTS), where),
        diagnostics=diagnostics,
        diagnostics_artifact=_diagnostics_artifact(attrs.get(TrialAttr.DIAGNOSTICS_ARTIFACT), where),
        worker=attrs.get(TrialAttr.WORKER),
        retried_from=trial.system_attrs.get("failed_trial"),
        released_from=None if released_from is None else int(released_from),
        released=TrialAttr.RELEASED in attrs,
        params=all_params,
        **per_seed,
    )


def completed_trials_by_config(trials: Iterable[FrozenTrial], where: str, strict: bool) -> dict[int, FrozenTrial]:
    """``{config_index: the earliest COMPLETE trial}`` of ``trials`` (``where`` names them in errors); more than one
    COMPLETE trial of a configuration raises :class:`DuplicateResultError`, or with ``strict=False`` warns."""
    by_config: dict[int, list[FrozenTrial]] = {}
    for trial in sorted(trials, key=lambda t: t.number):
        if trial.state != TrialState.COMPLETE:
            continue
        index = trial.user_attrs.get(TrialAttr.CONFIG_INDEX)
        if not _is_int(index):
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


#: The name of the phase studies' one objective (the seed-mean success S̄_t(λ)).
OBJECTIVE_NAMES: list[str] = ["success"]


def name_objective(study: optuna.Study) -> None:
    """Name the study's objective ``success`` (Optuna's metric names, shown by optuna-dashboard)."""
    if study.metric_names != OBJECTIVE_NAMES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(OBJECTIVE_NAMES)
