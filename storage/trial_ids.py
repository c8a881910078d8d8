"""The storage id of a trial: what Optuna's storage methods (``set_trial_user_attr``, ``set_trial_state_values``,
``get_trial``, …) take.

Optuna's :class:`~optuna.trial.FrozenTrial` and :class:`~optuna.trial.Trial` hold it but offer no public accessor; the
public way, ``storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)``, costs one query per trial,
and the readers go through thousands of trials. This module is the one place that reads the private attribute.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from optuna.trial import FrozenTrial, Trial

__all__ = ["storage_trial_id"]


def storage_trial_id(trial: FrozenTrial | Trial) -> int:
    """The id of ``trial`` in its storage (unique across the storage's studies, unlike ``trial.number``)."""
    return trial._trial_id
