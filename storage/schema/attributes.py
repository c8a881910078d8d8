"""The attributes a landscape keeps in the Optuna storage: the study and trial attribute keys as constants
(:class:`StudyAttr`, :class:`TrialAttr` and their groups, the param names, the statuses, the schema version) and the
validation of their values (:func:`check_study_attr`, :func:`check_trial_attrs`, :func:`recomputed_diagnostics`).

``storage/SCHEMA.md`` documents every key; :mod:`~gcrl_hpo.storage.schema.writers` writes them. Specs, agent configs
and designs are stored as the JSON-able dicts of their ``to_dict()`` methods.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from gcrl_hpo.storage.schema.errors import SchemaError
from gcrl_hpo.storage.schema.names import is_landscape_name
from gcrl_hpo.storage.schema.values import BestTrial, Lineage, checkpoint_refs, float_or_nan, is_int

__all__ = [
    "CARRIED_ATTRS",
    "CONFIG_ATTRS",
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
    "check_json",
    "check_study_attr",
    "check_trial_attrs",
    "recomputed_diagnostics",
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
    parse = {
        StudyAttr.LINEAGE: Lineage.from_dict,
        StudyAttr.BEST: BestTrial.from_dict,
        StudyAttr.RECOMPUTED_DIAGNOSTICS: recomputed_diagnostics,
    }.get(key)
    if parse is not None:
        if value is not None:
            parse(value)
        return
    rule = _scalar_study_rule(key, value) or _structured_study_rule(key, value)
    if rule is not None:
        raise SchemaError(f"study attribute {key}={value!r}: {rule}")


def _scalar_study_rule(key: str, value: Any) -> str | None:
    """The rule ``value`` breaks as study attribute ``key`` of a name, a number or the status; None if it keeps it or
    ``key`` is none of those."""
    if key == StudyAttr.LANDSCAPE:
        if not is_landscape_name(value):
            return "must be a landscape name (letters, digits, '-', '_', '.')"
    elif key in (StudyAttr.PHASE, StudyAttr.NUM_PHASES):
        if not is_int(value) or value < 1:
            return "must be an integer ≥ 1"
    elif key in (StudyAttr.START_STEP, StudyAttr.END_STEP):
        if not is_int(value) or value < 0:
            return "must be an integer ≥ 0"
    elif key == StudyAttr.STATUS:
        if value not in STATUSES:
            return f"must be one of {', '.join(STATUSES)}"
    return None


def _structured_study_rule(key: str, value: Any) -> str | None:
    """The rule ``value`` breaks as study attribute ``key`` of a dict or a list; None if it keeps it or ``key`` is
    none of those."""
    if key in (StudyAttr.SPEC, StudyAttr.AGENT_CONFIG):
        if not isinstance(value, Mapping):
            return "must be a dict (the object's to_dict())"
    elif key == StudyAttr.DESIGN:
        needed = {"index", "unit", "learning_rate", "awr_temperature"}
        if not isinstance(value, list) or not all(isinstance(p, Mapping) and needed <= set(p) for p in value):
            return f"must be a list of design points with keys {sorted(needed)}"
    elif key == StudyAttr.PHASE_STEPS:
        if not isinstance(value, list) or not value or not all(is_int(v) and v >= 1 for v in value):
            return "must be a non-empty list of positive integers"
        if any(b <= a for a, b in zip(value, value[1:], strict=False)):
            return "must be strictly increasing"
    elif key == StudyAttr.DATASET_FINGERPRINT:
        splits_ok = isinstance(value, Mapping) and all(
            isinstance(value.get(split), Mapping) and {"file", "sha256"} <= set(value[split])
            for split in ("train", "val")
        )
        if not splits_ok or not isinstance(value.get("algorithm"), str):
            return "must be {algorithm, train: {file, sha256}, val: {file, sha256}}"
    elif key == StudyAttr.PROVENANCE:
        if not isinstance(value, Mapping) or not isinstance(value.get("gcrl_hpo"), str):
            return "must be a dict with at least gcrl_hpo (the version), as landscape.provenance writes it"
    return None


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


def check_json(where: str, value: Any) -> None:
    """:class:`SchemaError` (naming ``where``) if ``value`` is not JSON-serialisable."""
    try:
        json.dumps(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{where}: not JSON-serialisable ({err})") from None


def check_trial_attrs(values: Mapping[str, Any], seeds: Sequence[int] | None) -> None:
    """:class:`SchemaError` if a value of ``values`` (JSON-able, as stored) is not a valid value of its trial attribute
    or not JSON-serialisable; per-seed lists must have one value per seed of ``seeds`` (unchecked when None)."""
    for key, value in values.items():
        if key == TrialAttr.CHECKPOINTS:
            checkpoint_refs(value, "trial attribute checkpoints")
        if key in PER_SEED_ATTRS:
            rule = _per_seed_rule(value, seeds)
        else:
            rule = _config_trial_rule(key, value) or _result_trial_rule(key, value)
        if rule is not None:
            raise SchemaError(f"trial attribute {key}={value!r}: {rule}")
        if key == TrialAttr.START_FROM:
            checkpoint_refs(value.get("checkpoints"), "trial attribute start_from.checkpoints")
        check_json(f"trial attribute {key}", value)


def _per_seed_rule(value: Any, seeds: Sequence[int] | None) -> str | None:
    """The rule ``value`` breaks as a per-seed trial attribute of a trial with ``seeds``; None if it keeps it."""
    if not isinstance(value, list):
        return "must be a list with one value per seed"
    if seeds is not None and len(value) != len(seeds):
        return f"has {len(value)} values for {len(seeds)} seeds {list(seeds)}"
    return None


def _config_trial_rule(key: str, value: Any) -> str | None:
    """The rule ``value`` breaks as configuration attribute ``key`` (:data:`CONFIG_ATTRS`) of a trial; None if it keeps
    it or ``key`` is not one (``start_from``'s checkpoints are checked by :func:`checkpoint_refs`)."""
    if key == TrialAttr.CONFIG_INDEX and (not is_int(value) or value < 0):
        return "must be an integer ≥ 0 (the design point's index)"
    if key == TrialAttr.SEEDS and (not isinstance(value, list) or not value or not all(is_int(s) for s in value)):
        return "must be a non-empty list of integer seeds"
    if key == TrialAttr.START_FROM and (
        not isinstance(value, Mapping) or not {"from_phase", "trial_number", "config_index"} <= set(value)
    ):
        return "must be {from_phase, trial_number, config_index, checkpoints}"
    return None


def _result_trial_rule(key: str, value: Any) -> str | None:
    """The rule ``value`` breaks as trial attribute ``key`` of a running trial, other than a per-seed list or
    ``checkpoints``; None if it keeps it or ``key`` is none of those."""
    if key == TrialAttr.DIAGNOSTICS and (
        not isinstance(value, Mapping) or not all(isinstance(v, list) for v in value.values())
    ):
        return "must be a dict of per-seed lists ({name: [value per seed]})"
    if key in (TrialAttr.DIAGNOSTICS_ARTIFACT, TrialAttr.CURVES_ARTIFACT) and (
        not isinstance(value, Mapping)
        or set(value) != {"artifact_id", "sha256"}
        or not all(isinstance(v, str) and v for v in value.values())
    ):
        return "must be {artifact_id, sha256} (two non-empty strings)"
    if key == TrialAttr.BATCH_MEMBERS and not (is_int(value) and value >= 1):
        return "must be a positive integer (the members of the batch the trial trained in)"
    if key == TrialAttr.WORKER and not isinstance(value, str):
        return "must be a string <host>:<pid>"
    if key == TrialAttr.SNAPSHOT and not (
        isinstance(value, Mapping)
        and all(isinstance(value.get(k), str) and value[k] for k in ("artifact_id", "sha256"))
        and all(is_int(value.get(k)) and value[k] >= 0 for k in ("step", "trial_number"))
    ):
        return "must be {artifact_id, sha256, step, trial_number, ...}"
    if key == TrialAttr.RESUMED_FROM and not (
        isinstance(value, Mapping) and all(is_int(value.get(k)) and value[k] >= 0 for k in ("trial_number", "step"))
    ):
        return "must be {trial_number, step, ...}"
    return None
