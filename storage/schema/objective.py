"""What a phase study's trials are to Optuna: their params' distributions (:func:`param_distributions`), their value
(:func:`trial_value`, stored at :data:`VALUE_DIGITS` decimals) and the objective's name (:data:`OBJECTIVE_NAMES`,
:func:`name_objective`).

``storage/SCHEMA.md`` ("Trials") documents them.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution

from gcrl_hpo.storage.schema.attributes import PARAM_NAMES
from gcrl_hpo.storage.schema.errors import SchemaError
from gcrl_hpo.storage.schema.values import is_int

__all__ = ["OBJECTIVE_NAMES", "VALUE_DIGITS", "name_objective", "param_distributions", "trial_value"]

#: The name of the phase studies' one objective (the seed-mean success S̄_t(λ)).
OBJECTIVE_NAMES: list[str] = ["success"]

#: Decimals a trial value is stored (and compared) at: its seeds' successes are fractions of episodes, and their mean
#: is stored as the fraction it is (0.3, not 0.30000000000000004).
VALUE_DIGITS = 12


def trial_value(success: Sequence[float]) -> float:
    """A trial's value S̄_t(λ): the mean success over its seeds, rounded to :data:`VALUE_DIGITS` decimals."""
    if not success:
        raise SchemaError("a trial's value needs at least one seed's success")
    return round(float(sum(float(s) for s in success) / len(success)), VALUE_DIGITS)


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
