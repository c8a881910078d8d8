"""The attributes a landscape keeps in the Optuna storage: the study and trial attribute keys as constants, their
validation, and the writers that refuse unknown keys and malformed values (:func:`write_study_attrs`,
:func:`write_trial_attrs`, :func:`enqueue_config`), with the trials' Optuna distributions
(:func:`param_distributions`), value (:func:`trial_value`) and objective name (:func:`name_objective`).

``storage/SCHEMA.md`` documents every key. Specs, agent configs and designs are stored as the JSON-able dicts of their
``to_dict()`` methods.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution
from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.storage.schema.errors import SchemaError
from gcrl_hpo.storage.schema.names import is_landscape_name
from gcrl_hpo.storage.schema.values import BestTrial, Lineage, checkpoint_refs, float_or_nan, is_int

__all__ = [
    "CARRIED_ATTRS",
    "CONFIG_ATTRS",
    "OBJECTIVE_NAMES",
    "PARAM_NAMES",
    "OPTIONAL_PER_SEED_ATTRS",
    "PER_SEED_ATTRS",
    "RELEASED_FROM_ATTR",
    "RESULT_ATTRS",
    "SCHEMA_VERSION",
    "STATUSES",
    "STATUS_COMPLETE",
    "STATUS_RUNNING",
    "STUDY_ATTRS",
    "TRIAL_ATTRS",
    "StudyAttr",
    "TrialAttr",
    "check_study_attr",
    "enqueue_config",
    "name_objective",
    "param_distributions",
    "recomputed_diagnostics",
    "trial_value",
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

#: The name of the phase studies' one objective (the seed-mean success S̄_t(λ)).
OBJECTIVE_NAMES: list[str] = ["success"]

#: Trial system attribute on the WAITING copy that :func:`~gcrl_hpo.storage.trial_queue.release_trials` makes of a
#: released trial: the released trial's number.
RELEASED_FROM_ATTR = "gcrl_hpo.released_from"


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
    PROVENANCE = "provenance"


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
    DIAGNOSTICS_SECONDS = "diagnostics_seconds"
    BATCH_MEMBERS = "batch_members"
    CHECKPOINTS = "checkpoints"
    DIAGNOSTICS = "diagnostics"
    DIAGNOSTICS_ARTIFACT = "diagnostics_artifact"
    CURVES_ARTIFACT = "curves_artifact"
    WORKER = "worker"
    RELEASED = "released"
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
    TrialAttr.DIAGNOSTICS_SECONDS,
)
#: Per-seed trial attributes that trials stored before they were recorded lack (every other one a COMPLETE trial has).
OPTIONAL_PER_SEED_ATTRS: tuple[str, ...] = (TrialAttr.DIAGNOSTICS_SECONDS,)
#: Trial attributes a trial gains while it runs that are carried to its retry or release copy: the latest training
#: snapshot, which the copy resumes from.
CARRIED_ATTRS: tuple[str, ...] = (TrialAttr.SNAPSHOT,)
#: Trial attributes a trial gains while it runs (never carried to a retry or release copy).
RESULT_ATTRS: tuple[str, ...] = (
    *PER_SEED_ATTRS,
    TrialAttr.BATCH_MEMBERS,
    TrialAttr.CHECKPOINTS,
    TrialAttr.DIAGNOSTICS,
    TrialAttr.DIAGNOSTICS_ARTIFACT,
    TrialAttr.CURVES_ARTIFACT,
    TrialAttr.WORKER,
    TrialAttr.RELEASED,
    TrialAttr.RESUMED_FROM,
)
#: Every trial user attribute of the schema.
TRIAL_ATTRS: tuple[str, ...] = (*CONFIG_ATTRS, *CARRIED_ATTRS, *RESULT_ATTRS)


# ---------------------------------------------------------------------------------------------------------------------
# Validation


def check_study_attr(key: str, value: Any) -> None:
    """:class:`SchemaError` if ``value`` (JSON-able, as stored) is not a valid value of study attribute ``key``; a key
    the schema does not check passes."""

    def fail(rule: str) -> SchemaError:
        return SchemaError(f"study attribute {key}={value!r}: {rule}")

    if key == StudyAttr.LANDSCAPE:
        if not is_landscape_name(value):
            raise fail("must be a landscape name (letters, digits, '-', '_', '.')")
    elif key in (StudyAttr.PHASE, StudyAttr.NUM_PHASES):
        if not is_int(value) or value < 1:
            raise fail("must be an integer ≥ 1")
    elif key in (StudyAttr.START_STEP, StudyAttr.END_STEP):
        if not is_int(value) or value < 0:
            raise fail("must be an integer ≥ 0")
    elif key in (StudyAttr.SPEC, StudyAttr.AGENT_CONFIG):
        if not isinstance(value, Mapping):
            raise fail("must be a dict (the object's to_dict())")
    elif key == StudyAttr.DESIGN:
        needed = {"index", "unit", "learning_rate", "awr_temperature"}
        if not isinstance(value, list) or not all(isinstance(p, Mapping) and needed <= set(p) for p in value):
            raise fail(f"must be a list of design points with keys {sorted(needed)}")
    elif key == StudyAttr.PHASE_STEPS:
        if not isinstance(value, list) or not value or not all(is_int(v) and v >= 1 for v in value):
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
    elif key == StudyAttr.PROVENANCE:
        if not isinstance(value, Mapping) or not isinstance(value.get("gcrl_hpo"), str):
            raise fail("must be a dict with at least gcrl_hpo (the version), as landscape.provenance writes it")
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
        if not is_int(number) or not isinstance(diagnostics, Mapping):
            raise SchemaError(f"{where}: configs[{key!r}] needs an integer trial_number and a diagnostics dict")
        if not all(isinstance(v, list) for v in diagnostics.values()):
            raise SchemaError(f"{where}: configs[{key!r}].diagnostics must be per-seed lists")
        if artifact is not None and (
            not isinstance(artifact, Mapping) or not {"artifact_id", "sha256"} <= set(artifact)
        ):
            raise SchemaError(f"{where}: configs[{key!r}].artifact must be {{artifact_id, sha256}}")
        try:
            values = {str(k): tuple(float_or_nan(v) for v in vs) for k, vs in diagnostics.items()}
        except (TypeError, ValueError) as err:
            raise SchemaError(f"{where}: configs[{key!r}].diagnostics: {err}") from None
        out[int(key)] = {**entry, "diagnostics": values}
    return out


def _check_json(where: str, value: Any) -> None:
    try:
        json.dumps(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{where}: not JSON-serialisable ({err})") from None


def _check_trial_attrs(values: Mapping[str, Any], seeds: Sequence[int] | None) -> None:
    for key, value in values.items():
        where = f"trial attribute {key}={value!r}"
        if key == TrialAttr.CONFIG_INDEX and (not is_int(value) or value < 0):
            raise SchemaError(f"{where}: must be an integer ≥ 0 (the design point's index)")
        if key == TrialAttr.SEEDS and (not isinstance(value, list) or not value or not all(is_int(s) for s in value)):
            raise SchemaError(f"{where}: must be a non-empty list of integer seeds")
        if key in PER_SEED_ATTRS:
            if not isinstance(value, list):
                raise SchemaError(f"{where}: must be a list with one value per seed")
            if seeds is not None and len(value) != len(seeds):
                raise SchemaError(f"{where}: has {len(value)} values for {len(seeds)} seeds {list(seeds)}")
        if key == TrialAttr.CHECKPOINTS:
            checkpoint_refs(value, "trial attribute checkpoints")
        if key == TrialAttr.START_FROM:
            if not isinstance(value, Mapping) or not {"from_phase", "trial_number", "config_index"} <= set(value):
                raise SchemaError(f"{where}: must be {{from_phase, trial_number, config_index, checkpoints}}")
            checkpoint_refs(value.get("checkpoints"), "trial attribute start_from.checkpoints")
        if key == TrialAttr.DIAGNOSTICS and (
            not isinstance(value, Mapping) or not all(isinstance(v, list) for v in value.values())
        ):
            raise SchemaError(f"{where}: must be a dict of per-seed lists ({{name: [value per seed]}})")
        if key in (TrialAttr.DIAGNOSTICS_ARTIFACT, TrialAttr.CURVES_ARTIFACT) and (
            not isinstance(value, Mapping)
            or set(value) != {"artifact_id", "sha256"}
            or not all(isinstance(v, str) and v for v in value.values())
        ):
            raise SchemaError(f"{where}: must be {{artifact_id, sha256}} (two non-empty strings)")
        if key == TrialAttr.BATCH_MEMBERS and not (is_int(value) and value >= 1):
            raise SchemaError(f"{where}: must be a positive integer (the members of the batch the trial trained in)")
        if key == TrialAttr.WORKER and not isinstance(value, str):
            raise SchemaError(f"{where}: must be a string <host>:<pid>")
        if key == TrialAttr.SNAPSHOT and not (
            isinstance(value, Mapping)
            and all(isinstance(value.get(k), str) and value[k] for k in ("artifact_id", "sha256"))
            and all(is_int(value.get(k)) and value[k] >= 0 for k in ("step", "trial_number"))
        ):
            raise SchemaError(f"{where}: must be {{artifact_id, sha256, step, trial_number, ...}}")
        if key == TrialAttr.RESUMED_FROM and not (
            isinstance(value, Mapping) and all(is_int(value.get(k)) and value[k] >= 0 for k in ("trial_number", "step"))
        ):
            raise SchemaError(f"{where}: must be {{trial_number, step, ...}}")
        _check_json(f"trial attribute {key}", value)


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
        check_study_attr(key, value)
        _check_json(f"study attribute {key}", value)
    study.set_user_attr(StudyAttr.SCHEMA_VERSION, SCHEMA_VERSION)
    for key, value in values.items():
        study.set_user_attr(key, value)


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


#: Decimals a trial value is stored (and compared) at: its seeds' successes are fractions of episodes, and their mean
#: is stored as the fraction it is (0.3, not 0.30000000000000004).
VALUE_DIGITS = 12


def trial_value(success: Sequence[float]) -> float:
    """A trial's value S̄_t(λ): the mean success over its seeds, rounded to :data:`VALUE_DIGITS` decimals."""
    if not success:
        raise SchemaError("a trial's value needs at least one seed's success")
    return round(float(sum(float(s) for s in success) / len(success)), VALUE_DIGITS)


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
    (:func:`~gcrl_hpo.storage.trial_queue.claim_waiting_trials`) and analysis see them without ``ask()``.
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
# Params and objective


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
                if not all(is_int(v) for v in (low, high, step)):
                    raise ValueError(f"an int axis needs integer low, high and step, got {low!r}, {high!r}, {step!r}")
                out[name] = IntDistribution(low, high, log=log, step=step)
            elif kind == "float":
                out[name] = FloatDistribution(float(dim["low"]), float(dim["high"]), log=log)
            else:
                raise ValueError(f"type {kind!r} is not 'float' or 'int'")
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise SchemaError(f"search_space.{name}: {err!s} (expected {{low, high, log[, type, step]}})") from None
    return out


def name_objective(study: optuna.Study) -> None:
    """Name the study's objective ``success`` (Optuna's metric names, shown by optuna-dashboard)."""
    if study.metric_names != OBJECTIVE_NAMES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(OBJECTIVE_NAMES)
