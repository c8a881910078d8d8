"""Heartbeats of claimed trials, and failing the stale ones.

A worker keeps its claimed trials alive with :class:`HeartbeatThread`. A worker that dies stops beating, and the next
:func:`fail_stale` (any worker's, any machine's) fails its trials after the grace period and enqueues a WAITING copy of
each (:class:`RetryStaleTrial`, the storage's stale-trial callback), up to ``max_retry`` times per configuration. The
storage records the heartbeats (Optuna's ``RDBStorage`` heartbeat table; :func:`~gcrl_hpo.storage.rdb.open_storage`
sets the interval and the grace period).
"""

from __future__ import annotations

import copy
import logging
import threading
import warnings
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from types import TracebackType
from typing import Any

import optuna
from optuna.exceptions import ExperimentalWarning
from optuna.storages import BaseStorage, RetryHeartbeatStaleTrialCallback
from optuna.trial import FrozenTrial

from gcrl_hpo.storage.locks import study_lock
from gcrl_hpo.storage.outages import cause_text
from gcrl_hpo.storage.trial_copies import config_user_attrs, copyable_system_attrs

__all__ = [
    "DEFAULT_GRACE_FACTOR",
    "DEFAULT_HEARTBEAT_INTERVAL",
    "DEFAULT_MAX_RETRY",
    "HeartbeatThread",
    "RetryStaleTrial",
    "fail_stale",
    "heartbeat_enabled",
    "record_heartbeats",
]

_logger = logging.getLogger(__name__)

#: Seconds between heartbeats of a claimed trial.
DEFAULT_HEARTBEAT_INTERVAL = 10
#: The default grace period is this many heartbeat intervals (60 s at the default interval): five beats may be missed
#: (a stalled GPU step, a slow checkpoint upload, a database hiccup) before a trial counts as dead, and a dead worker's
#: trials are back in the queue within a minute, which is short next to a phase's training time. Optuna's own default
#: (2 intervals) fails live trials on the first hiccup, and a live trial failed as stale is trained twice.
DEFAULT_GRACE_FACTOR = 6
#: How many times a configuration whose worker died is re-enqueued (per phase) before it stays FAIL.
DEFAULT_MAX_RETRY = 3


class RetryStaleTrial(RetryHeartbeatStaleTrialCallback):
    """Optuna's :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback` for gcrl-hpo trials.

    When :func:`fail_stale` fails a trial whose heartbeats stopped, a WAITING copy with the same params, distributions
    and configuration attributes (``config_index``, ``seeds``) is enqueued, up to ``max_retry`` times per original
    trial (Optuna's ``failed_trial`` / ``retry_history`` system attributes count them). Unlike Optuna's callback, the
    copy does not inherit the dead trial's partial results, worker, artifact records or intermediate values; it does
    inherit its latest training snapshot (user attribute ``snapshot``), which its next worker resumes from.
    """

    def __init__(self, max_retry: int | None = DEFAULT_MAX_RETRY) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExperimentalWarning)
            super().__init__(max_retry=max_retry, inherit_intermediate_values=False)
        self.max_retry = max_retry
        self._local = threading.local()

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        clean = copy.deepcopy(trial)
        clean.user_attrs = config_user_attrs(trial.user_attrs)
        clean.system_attrs = copyable_system_attrs(trial.system_attrs)
        super().__call__(study, clean)
        failed = getattr(self._local, "failed", None)
        if failed is not None:
            failed.append(trial.number)

    def __getstate__(self) -> dict[str, Any]:  # the storage (and so this callback) may be pickled to a subprocess
        state = self.__dict__.copy()
        del state["_local"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._local = threading.local()

    @contextmanager
    def collect(self) -> Iterator[list[int]]:
        """Within the block, the numbers of the trials this thread's :func:`fail_stale` failed are collected."""
        self._local.failed = numbers = []
        try:
            yield numbers
        finally:
            self._local.failed = None


def heartbeat_enabled(storage: BaseStorage) -> bool:
    """Whether ``storage`` records heartbeats (an RDB storage opened with a heartbeat interval)."""
    get_interval = getattr(storage, "get_heartbeat_interval", None)
    return get_interval is not None and get_interval() is not None


def record_heartbeats(storage: BaseStorage, trial_ids: Iterable[int]) -> None:
    """Record one heartbeat now for each trial (a no-op on a storage without heartbeats)."""
    if not heartbeat_enabled(storage):
        return
    for trial_id in trial_ids:
        storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]


class HeartbeatThread:
    """Record heartbeats for ``trial_ids`` every ``interval`` seconds in a background thread until stopped.

    Use as a context manager around the training of claimed trials::

        with HeartbeatThread(storage, trial_ids):
            train(...)

    The first heartbeat is recorded before ``start()`` returns. A failed heartbeat (a database hiccup) is logged and
    retried at the next beat; the thread never raises into training. ``interval`` defaults to the storage's heartbeat
    interval. :meth:`discard` stops beating for one trial (e.g. once it is complete).
    """

    def __init__(self, storage: BaseStorage, trial_ids: Iterable[int], interval: float | None = None) -> None:
        self._storage = storage
        self._trial_ids = list(dict.fromkeys(trial_ids))
        if interval is None:
            interval = storage.get_heartbeat_interval() if heartbeat_enabled(storage) else None  # type: ignore[attr-defined]
        if interval is not None and interval <= 0:
            raise ValueError(f"interval={interval!r}: must be positive (seconds)")
        self.interval = interval
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.last_error: BaseException | None = None

    @property
    def trial_ids(self) -> list[int]:
        with self._lock:
            return list(self._trial_ids)

    def discard(self, trial_id: int) -> None:
        """Stop recording heartbeats for ``trial_id``."""
        with self._lock:
            if trial_id in self._trial_ids:
                self._trial_ids.remove(trial_id)

    def _beat(self) -> None:
        try:
            record_heartbeats(self._storage, self.trial_ids)
            self.last_error = None
        except Exception as err:  # noqa: BLE001 - a heartbeat must never kill training
            self.last_error = err
            _logger.warning("heartbeat failed (retrying in %s s): %s", self.interval, cause_text(err))

    def _run(self) -> None:
        assert self.interval is not None
        try:
            while not self._stop.wait(self.interval):
                self._beat()
        finally:
            remove_session = getattr(self._storage, "remove_session", None)
            if remove_session is not None:
                remove_session()

    def start(self) -> None:
        """Record a heartbeat now, then keep recording in the background (nothing happens without heartbeats)."""
        if self.interval is None or self._thread is not None:
            return
        self._beat()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gcrl-hpo-heartbeat", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background thread and wait for it."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        self._thread = None

    def __enter__(self) -> HeartbeatThread:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.stop()


def fail_stale(storage: BaseStorage, study: optuna.Study) -> list[int]:
    """Fail the RUNNING trials of ``study`` (loaded from ``storage``) whose heartbeats stopped more than the grace
    period ago.

    Wraps :func:`optuna.storages.fail_stale_trials`: each trial failed here gets a WAITING retry copy from the
    storage's :class:`RetryStaleTrial` (up to ``max_retry`` times). Safe to call from many workers at once: a trial is
    failed (and copied) by exactly one of them. Returns the numbers of the trials this call failed.
    """
    callback = storage.get_heartbeat_stale_trial_callback() if heartbeat_enabled(storage) else None
    # Under the landscape's lock: between failing a trial and enqueuing its copy, a manager must not see the
    # configuration without a live trial (and enqueue it a second time).
    with study_lock(storage, study.study_name), warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)
        if isinstance(callback, RetryStaleTrial):
            with callback.collect() as numbers:
                optuna.storages.fail_stale_trials(study)
            return sorted(numbers)
        optuna.storages.fail_stale_trials(study)
    return []
