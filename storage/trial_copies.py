"""What a WAITING copy of a trial carries, whether it is a stale trial's retry (:class:`~gcrl_hpo.storage.heartbeats.
RetryStaleTrial`) or a released trial's copy (:func:`~gcrl_hpo.storage.trial_queue.release_trials`): the
configuration and the latest training snapshot, never the dead trial's results (``storage/SCHEMA.md``)."""

from __future__ import annotations

from typing import Any

from gcrl_hpo.storage.schema.attributes import RESULT_ATTRS

__all__ = ["config_user_attrs", "copyable_system_attrs"]

# System attributes of a trial that belong to that trial only and are never copied to its retry or release copy:
# Optuna's artifact records (``artifacts:<id>``, see optuna.artifacts.upload_artifact).
_TRIAL_ONLY_SYSTEM_PREFIXES = ("artifacts:",)
# User attributes a trial gains while it runs (results, the worker, where it resumed from); a copy starts without
# them. Everything else is carried over: the configuration (config_index, seeds) and the latest training snapshot
# (``snapshot``, schema.CARRIED_ATTRS), which the copy resumes from.
_RESULT_USER_ATTRS = RESULT_ATTRS


def config_user_attrs(user_attrs: dict[str, Any]) -> dict[str, Any]:
    """The user attributes a copy starts with: all but the results (``RESULT_ATTRS``)."""
    return {key: value for key, value in user_attrs.items() if key not in _RESULT_USER_ATTRS}


def copyable_system_attrs(system_attrs: dict[str, Any]) -> dict[str, Any]:
    """The system attributes a copy starts with: all but those of the trial alone (its artifact records)."""
    return {key: value for key, value in system_attrs.items() if not key.startswith(_TRIAL_ONLY_SYSTEM_PREFIXES)}
