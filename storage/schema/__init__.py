"""The schema of what a landscape keeps in the Optuna storage, and the typed helpers that write and read it.

Everything is written down in ``storage/SCHEMA.md``; this package is its code, and every name below is imported from
here (``from gcrl_hpo.storage.schema import read_landscape``). Its modules, each importing only those above it:

* :mod:`~gcrl_hpo.storage.schema.errors`: :class:`SchemaError`, :class:`LandscapeNotFoundError`,
  :class:`DuplicateResultError`.
* :mod:`~gcrl_hpo.storage.schema.names`: the phase study names ``<landscape>/phase-<i>`` (:func:`study_name`,
  :func:`parse_study_name`), the artifact file names and :func:`worker_id`.
* :mod:`~gcrl_hpo.storage.schema.values`: the structured attribute values :class:`CheckpointRef`, :class:`Lineage`
  and :class:`BestTrial`.
* :mod:`~gcrl_hpo.storage.schema.attributes`: the attribute keys (:class:`StudyAttr`, :class:`TrialAttr` and their
  groups) and the validation of their values (:func:`recomputed_diagnostics` among it).
* :mod:`~gcrl_hpo.storage.schema.objective`: the trials' Optuna side: their distributions
  (:func:`param_distributions`), their value (:func:`trial_value`, :data:`VALUE_DIGITS`) and the objective's name
  (:func:`name_objective`).
* :mod:`~gcrl_hpo.storage.schema.writers`: the writers that refuse unknown keys and malformed values
  (:func:`write_study_attrs`, :func:`write_trial_attrs`, :func:`enqueue_config`).
* :mod:`~gcrl_hpo.storage.schema.best`: the one rule for a phase's best trial (:func:`pick_best`).
* :mod:`~gcrl_hpo.storage.schema.records`: the typed records and the readers analysis uses (:func:`read_landscape`,
  :func:`list_landscapes`, :func:`trial_record`, :func:`completed_configs`; as pandas frames:
  :mod:`gcrl_hpo.storage.frames`).

Nothing outside ``gcrl_hpo.storage`` should read study or trial attributes by string. The storage layer knows nothing
of specs, agents or designs as Python objects (the data flows landscape → storage): they are stored and returned as
the JSON-able dicts of their ``to_dict()`` methods.
"""

from __future__ import annotations

from gcrl_hpo.storage.schema.attributes import (
    CARRIED_ATTRS,
    CONFIG_ATTRS,
    OPTIONAL_PER_SEED_ATTRS,
    PARAM_NAMES,
    PER_SEED_ATTRS,
    RESULT_ATTRS,
    SCHEMA_VERSION,
    STATUS_COMPLETE,
    STATUS_RUNNING,
    STATUSES,
    STUDY_ATTRS,
    TRIAL_ATTRS,
    StudyAttr,
    TrialAttr,
)
from gcrl_hpo.storage.schema.attributes import RELEASED_FROM_ATTR as RELEASED_FROM_ATTR
from gcrl_hpo.storage.schema.attributes import recomputed_diagnostics as recomputed_diagnostics
from gcrl_hpo.storage.schema.best import best_key, pick_best
from gcrl_hpo.storage.schema.errors import DuplicateResultError, LandscapeNotFoundError, SchemaError
from gcrl_hpo.storage.schema.names import (
    checkpoint_filename,
    curves_filename,
    diagnostics_filename,
    parse_snapshot_artifact_id,
    parse_study_name,
    snapshot_artifact_id,
    study_name,
    worker_id,
)
from gcrl_hpo.storage.schema.objective import OBJECTIVE_NAMES as OBJECTIVE_NAMES
from gcrl_hpo.storage.schema.objective import VALUE_DIGITS, param_distributions, trial_value
from gcrl_hpo.storage.schema.objective import name_objective as name_objective
from gcrl_hpo.storage.schema.records import (
    LandscapeRecord,
    PhaseRecord,
    TrialRecord,
    completed_configs,
    completed_trials_by_config,
    list_landscapes,
    missing_configs,
    read_landscape,
    read_phase,
    trial_record,
)
from gcrl_hpo.storage.schema.values import BestTrial, CheckpointRef, Lineage
from gcrl_hpo.storage.schema.writers import enqueue_config, write_study_attrs, write_trial_attrs

__all__ = [
    "CARRIED_ATTRS",
    "CONFIG_ATTRS",
    "PARAM_NAMES",
    "OPTIONAL_PER_SEED_ATTRS",
    "PER_SEED_ATTRS",
    "RESULT_ATTRS",
    "SCHEMA_VERSION",
    "STATUSES",
    "STATUS_COMPLETE",
    "STATUS_RUNNING",
    "STUDY_ATTRS",
    "TRIAL_ATTRS",
    "VALUE_DIGITS",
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
    "best_key",
    "checkpoint_filename",
    "completed_trials_by_config",
    "completed_configs",
    "curves_filename",
    "diagnostics_filename",
    "enqueue_config",
    "list_landscapes",
    "missing_configs",
    "param_distributions",
    "parse_study_name",
    "read_landscape",
    "read_phase",
    "parse_snapshot_artifact_id",
    "pick_best",
    "snapshot_artifact_id",
    "study_name",
    "trial_record",
    "trial_value",
    "worker_id",
    "write_study_attrs",
    "write_trial_attrs",
]
