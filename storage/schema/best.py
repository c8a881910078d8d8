"""The best trial of a phase: the one rule gcrl-hpo, Optuna and optuna-dashboard share.

A phase's best is its COMPLETE trial with the highest mean success S̄_t(λ) (the trial value); ties by the higher mean
R_dist; then the lower config index. Trial values are means of fractions of episodes, stored rounded to
:data:`VALUE_DIGITS` decimals (:func:`~gcrl_hpo.storage.schema.objective.trial_value`), and compared at that
rounding, so that two configurations with the same success tie however their seeds' fractions added up in floating
point (``0.2`` and ``0.4`` average to ``0.30000000000000004``).

The manager records the best of each complete phase (study attribute ``best``) and continues the next phase from it;
the storage gcrl-hpo opens (``storage.rdb.open_storage``) answers Optuna's ``study.best_trial`` with the same trial,
and so does optuna-dashboard served by ``gcrl-hpo dashboard``. (Optuna's own storage, e.g. ``optuna best-trial``
on the URL, takes the first trial with the highest value.)
"""

from __future__ import annotations

from collections.abc import Iterable

from optuna.trial import FrozenTrial

from gcrl_hpo.storage.schema.attributes import TrialAttr
from gcrl_hpo.storage.schema.objective import VALUE_DIGITS

__all__ = ["best_key", "pick_best"]


def best_key(trial: FrozenTrial) -> tuple[float, float, int]:
    """The sort key of the rule (smallest first): −value (rounded), −mean R_dist, config index."""
    r_dist = trial.user_attrs.get(TrialAttr.R_DIST) or [0.0]
    value = round(float(trial.value), VALUE_DIGITS)
    return (-value, -sum(r_dist) / len(r_dist), int(trial.user_attrs[TrialAttr.CONFIG_INDEX]))


def pick_best(trials: Iterable[FrozenTrial]) -> FrozenTrial:
    """The best of ``trials`` (COMPLETE trials of one phase, each with its config index) by the rule above."""
    return min(trials, key=best_key)
