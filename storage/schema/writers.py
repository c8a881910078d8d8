"""The writers of a landscape's attributes, which refuse unknown keys and malformed values before anything is written:
:func:`write_study_attrs` (phase-study attributes), :func:`write_trial_attrs` (a trial's attributes) and
:func:`enqueue_config` (a configuration as a WAITING trial with its params, distributions and seeds).

Values may be the schema's dataclasses or anything with ``to_dict()``; they are stored as JSON-able values
(``storage/SCHEMA.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, IntDistribution
from optuna.storages import BaseStorage
from optuna.trial import TrialState

from gcrl_hpo.storage.schema.attributes import (
    PARAM_NAMES,
    PER_SEED_ATTRS,
    SCHEMA_VERSION,
    STUDY_ATTRS,
    TRIAL_ATTRS,
    StudyAttr,
    TrialAttr,
    check_json,
    check_study_attr,
    check_trial_attrs,
)
from gcrl_hpo.storage.schema.errors import SchemaError

__all__ = ["enqueue_config", "write_study_attrs", "write_trial_attrs"]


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

    Values may be the schema's dataclasses (:class:`~gcrl_hpo.storage.schema.values.Lineage`,
    :class:`~gcrl_hpo.storage.schema.values.BestTrial`) or anything with ``to_dict()``; tuples become lists. Unknown
    keys and malformed values raise :class:`SchemaError` before anything is written. The schema version is written
    too.
    """
    allowed = set(STUDY_ATTRS) - {StudyAttr.SCHEMA_VERSION}
    unknown = sorted(set(attrs) - allowed)
    if unknown:
        raise SchemaError(f"unknown study attribute(s) {unknown}; the schema's are {sorted(allowed)}")
    values = {key: _json_value(value) for key, value in attrs.items()}
    for key, value in values.items():
        check_study_attr(key, value)
        check_json(f"study attribute {key}", value)
    study.set_user_attr(StudyAttr.SCHEMA_VERSION, SCHEMA_VERSION)
    for key, value in values.items():
        study.set_user_attr(key, value)


def write_trial_attrs(storage: BaseStorage, trial_id: int, **attrs: Any) -> None:
    """Set trial user attributes of an unfinished trial (keyword names are the :class:`TrialAttr` keys).

    Per-seed lists must have one value per seed (the ``seeds`` given here, or else the trial's). Write the results
    and then complete the trial with its value :func:`~gcrl_hpo.storage.schema.objective.trial_value`
    (``storage.set_trial_state_values(trial_id, TrialState.COMPLETE, [value])``): a trial's results are read only once
    it is COMPLETE.
    """
    allowed = set(TRIAL_ATTRS) - {TrialAttr.RELEASED}
    unknown = sorted(set(attrs) - allowed)
    if unknown:
        raise SchemaError(f"unknown trial attribute(s) {unknown}; the schema's are {sorted(allowed)}")
    values = {key: _json_value(value) for key, value in attrs.items()}
    seeds = values.get(TrialAttr.SEEDS)
    if seeds is None and any(key in PER_SEED_ATTRS for key in values):
        seeds = storage.get_trial_user_attrs(trial_id).get(TrialAttr.SEEDS)
    check_trial_attrs(values, seeds if isinstance(seeds, list) else None)
    for key, value in values.items():
        storage.set_trial_user_attr(trial_id, key, value)


def enqueue_config(
    study: optuna.Study,
    config_index: int,
    params: Mapping[str, float | int],
    distributions: Mapping[str, BaseDistribution],
    seeds: Sequence[int],
    start_from: Mapping[str, Any] | None = None,
) -> None:
    """Enqueue configuration ``config_index`` as a WAITING trial carrying its params, distributions and seeds.

    ``start_from`` (``{from_phase, trial_number, config_index, checkpoints}``, a
    :class:`~gcrl_hpo.storage.schema.values.Lineage` dict): the trial continues these checkpoints instead of the
    phase's lineage (a tuning study's promoted configuration continues its own).

    ``params`` and ``distributions`` name the same axes, η and α among them
    (:func:`~gcrl_hpo.storage.schema.objective.param_distributions`); a value of an ``IntDistribution`` axis must be an
    integer.

    Unlike ``study.enqueue_trial`` (which keeps the params in a ``fixed_params`` system attribute until a sampler
    suggests them), the WAITING trial already has its params and distributions, so a worker that claims it directly
    (:func:`~gcrl_hpo.storage.trial_queue.claim_waiting_trials`) and analysis see them without ``ask()``.
    """
    user_attrs: dict[str, Any] = {TrialAttr.CONFIG_INDEX: config_index, TrialAttr.SEEDS: [int(s) for s in seeds]}
    if start_from is not None:
        user_attrs[TrialAttr.START_FROM] = _json_value(start_from)
    check_trial_attrs(user_attrs, None)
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
