"""The Optuna RDB: opening it (fast, with a clear error), heartbeats, and the multi-worker trial queue.

Workers never call ``study.ask()``: the design's points are enqueued as WAITING trials and a worker *claims* them
(:func:`claim_waiting_trials`), so no worker ever invents a point (QMCSampler would) and each configuration is trained
by exactly one worker at a time. A claimed trial is kept alive by heartbeats (:class:`HeartbeatThread`); a worker that
dies stops beating, and the next :func:`fail_stale` (any worker's, any machine's) fails its trials after the grace
period and enqueues a WAITING copy of each (:class:`RetryStaleTrial`), up to ``max_retry`` times per configuration. A
worker stopped with Ctrl-C gives its trials back at once (:func:`release_trials`). The details, and what the trials
look like afterwards, are in ``storage/SCHEMA.md``.

Why a claim is exclusive: Optuna's ``RDBStorage.set_trial_state_values(trial_id, RUNNING)`` reads the trial with
``SELECT … FOR UPDATE`` and returns ``False`` unless the trial is still WAITING (and raises
``UpdateFinishedTrialError`` when it is already finished), all inside one transaction. On PostgreSQL the row lock makes
every concurrent claimant wait for the winner's commit and then see RUNNING, so exactly one gets ``True``. SQLite
ignores ``FOR UPDATE``, and Python's sqlite3 driver opens its transaction only at the first write, so two processes
could both read WAITING and both "win"; :func:`open_storage` therefore makes every SQLite transaction
``BEGIN IMMEDIATE`` (the write lock is taken before the read), which gives SQLite the same read-check-write atomicity.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import logging
import os
import sqlite3
import threading
import time
import urllib.parse
import warnings
from collections.abc import Callable, Hashable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import optuna
import sqlalchemy
import sqlalchemy.exc
from optuna.exceptions import ExperimentalWarning, UpdateFinishedTrialError
from optuna.storages import BaseStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from gcrl_hpo.storage.interruption import interrupt_point, storage_call
from gcrl_hpo.storage.locks import landscape_lock
from gcrl_hpo.storage.outages import DEFAULT_OUTAGE_SECONDS, cause_text, ride_out
from gcrl_hpo.storage.schema.attributes import RELEASED_FROM_ATTR, RESULT_ATTRS, TrialAttr
from gcrl_hpo.storage.schema.best import pick_best
from gcrl_hpo.storage.schema.names import parse_study_name
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.urls import StorageError, mask_password, resolve_storage_url, sqlite_path, storage_kind

__all__ = [
    "DEFAULT_GRACE_FACTOR",
    "DEFAULT_HEARTBEAT_INTERVAL",
    "DEFAULT_MAX_RETRY",
    "POSTGRES_CONNECT_TIMEOUT",
    "RELEASED_ATTR",
    "RELEASED_FROM_ATTR",
    "SQLITE_BUSY_TIMEOUT",
    "HeartbeatThread",
    "RetryStaleTrial",
    "StorageMissingError",
    "StorageUnreachableError",
    "claim_waiting_trials",
    "fail_stale",
    "open_storage",
    "record_heartbeats",
    "release_trials",
    "storage_kind",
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
#: Seconds a PostgreSQL connection attempt may take before the storage counts as unreachable.
POSTGRES_CONNECT_TIMEOUT = 5
#: Tries to open a new storage whose tables another process is creating at the same moment.
_CREATE_ATTEMPTS = 3
#: Seconds a SQLite connection waits for another process's write lock (several local workers share one file).
SQLITE_BUSY_TIMEOUT = 60
#: Trial user attribute set on a trial given back by :func:`release_trials` (then FAIL).
RELEASED_ATTR = TrialAttr.RELEASED

# System attributes of a trial that belong to that trial only and are never copied to its retry or release copy:
# Optuna's artifact records (``artifacts:<id>``, see optuna.artifacts.upload_artifact).
_TRIAL_ONLY_SYSTEM_PREFIXES = ("artifacts:",)
# User attributes a trial gains while it runs (results, the worker, where it resumed from); a copy starts without
# them. Everything else is carried over: the configuration (config_index, seeds) and the latest training snapshot
# (``snapshot``, schema.CARRIED_ATTRS), which the copy resumes from.
_RESULT_USER_ATTRS = RESULT_ATTRS


class StorageUnreachableError(StorageError):
    """The Optuna storage cannot be opened; the message names the (masked) URL, the reason and the fix."""


class StorageMissingError(StorageUnreachableError):
    """``open_storage(create=False)`` found no storage at the URL (no SQLite file, no Optuna tables)."""


_FIX_POSTGRES = (
    "start the PostgreSQL server (or check that it runs), check host, port, user, password and database name in the "
    "URL, or pass another --storage URL / set GCRL_HPO_STORAGE"
)
_FIX_SQLITE = (
    "use a writable folder for the SQLite file: pass --storage sqlite:///path/to/gcrl_hpo.db or set GCRL_HPO_STORAGE"
)


def _unreachable(url: str, reason: str, fix: str, password: str | None = None) -> StorageUnreachableError:
    if password:
        reason = reason.replace(password, "***")
    stop = "" if reason.endswith((".", "?", "!")) else "."
    kind = StorageMissingError if fix == _FIX_MISSING else StorageUnreachableError
    return kind(f"cannot open the Optuna storage {mask_password(url)}: {reason}{stop} Fix: {fix}")


_FIX_MISSING = (
    "check the path (or the URL) for a typo; read-only commands never create a storage: a landscape's storage is "
    "created by `gcrl-hpo run SPEC --storage URL`"
)


def _check_sqlite_file(url: str, path: Path, create: bool = True) -> None:
    """Refuse, without touching anything, a SQLite path that cannot become or is not an Optuna SQLite storage
    (``create=False``: that is not already one)."""
    parent = path.parent
    if not create and not path.exists():
        where = f"the folder {parent} does not exist" if not parent.is_dir() else f"{path} does not exist"
        raise _unreachable(url, f"there is no storage there ({where})", _FIX_MISSING)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise _unreachable(url, f"cannot create the folder {parent} ({cause_text(err)})", _FIX_SQLITE) from None
    if not parent.is_dir():
        raise _unreachable(url, f"{parent} is not a folder", _FIX_SQLITE)
    if path.is_dir():
        raise _unreachable(url, f"{path} is a folder, not a SQLite file", _FIX_SQLITE)
    if not path.exists():
        return
    try:
        if path.stat().st_size == 0:  # an empty file: SQLite makes it a database
            if not create:
                raise _unreachable(url, f"{path} is an empty file, not an Optuna storage", _FIX_MISSING)
            return
    except OSError as err:
        raise _unreachable(url, f"cannot read {path} ({cause_text(err)})", _FIX_SQLITE) from None
    # Only SQLite itself touches the file. Opening and closing it with plain file I/O (e.g. to read the magic header)
    # would drop this process's POSIX locks on it while its own SQLite connections are open: another process could
    # then take itself for the last user of the WAL and delete it under those connections, and the next connection
    # here would see "database disk image is malformed". A plain connection that only reads (not ``mode=ro``, which
    # may read the WAL without the shared wal-index) writes nothing.
    try:
        connection = sqlite3.connect(path, timeout=5)
        try:
            tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            connection.close()
    except sqlite3.DatabaseError as err:
        if "not a database" in str(err):
            raise _unreachable(
                url, f"{path} exists but is not a SQLite database", "point --storage at another file, or move it away"
            ) from None
        raise _unreachable(url, f"{path} is not a readable SQLite database ({cause_text(err)})", _FIX_SQLITE) from None
    except sqlite3.Error as err:
        raise _unreachable(url, f"{path} is not a readable SQLite database ({cause_text(err)})", _FIX_SQLITE) from None
    if tables and not {"studies", "version_info"} & tables:
        raise _unreachable(
            url,
            f"{path} is a SQLite database of another application (tables: {', '.join(sorted(tables)[:5])})",
            "point --storage at a new file or an Optuna storage",
        )
    if not tables and not create:
        raise _unreachable(url, f"{path} is an empty SQLite database, not an Optuna storage", _FIX_MISSING)


def _check_postgres_tables(url: str, engine_kwargs: dict[str, Any], password: str | None) -> None:
    """Refuse (for a read-only open) a PostgreSQL database that holds no Optuna tables, creating nothing."""
    engine = sqlalchemy.create_engine(url, **engine_kwargs)
    try:
        found = sqlalchemy.inspect(engine).has_table("version_info")
    except sqlalchemy.exc.SQLAlchemyError as err:
        raise _unreachable(url, cause_text(err), _FIX_POSTGRES, password) from None
    finally:
        engine.dispose()
    if not found:
        raise _unreachable(url, "the database holds no Optuna storage (no Optuna tables)", _FIX_MISSING, password)


def _sqlite_on_connect(dbapi_connection: Any, connection_record: Any) -> None:
    # WAL: readers (optuna-dashboard, analysis) never block a writer and are never blocked by one. The mode is a
    # property of the file; asking again on every connection is a no-op. (WAL needs a local filesystem, which a
    # SQLite storage needs anyway.)
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
    finally:
        cursor.close()


@dataclass(frozen=True)
class _OpenExistingSqlite:
    """Connect to the SQLite file at ``path`` without ever creating it (URI ``mode=rw``): a storage file deleted
    under a running process makes its next storage call fail ("unable to open database file"), never a new empty
    storage. A dataclass, not a lambda, so the storage still pickles."""

    path: str

    def __call__(self) -> sqlite3.Connection:
        # isolation_level=None: the driver opens no transactions of its own; _sqlite_on_begin opens them.
        # check_same_thread=False: pooled connections serve the heartbeat thread too (SQLAlchemy's default for files).
        return sqlite3.connect(
            f"file:{urllib.parse.quote(self.path)}?mode=rw",
            uri=True,
            timeout=SQLITE_BUSY_TIMEOUT,
            isolation_level=None,
            check_same_thread=False,
        )


def _sqlite_on_begin(connection: sqlalchemy.Connection) -> None:
    # Take the write lock before the first read, so Optuna's read-check-write steps (claiming a WAITING trial, failing
    # a stale one) are atomic across processes, as SELECT … FOR UPDATE makes them on PostgreSQL.
    connection.exec_driver_sql("BEGIN IMMEDIATE")


def _file_identity(path: str) -> tuple[int, int] | None:
    try:
        stat = os.stat(path)
    except OSError:
        return None
    return stat.st_dev, stat.st_ino


def _sqlite_on_connect_record(dbapi_connection: Any, connection_record: Any) -> None:
    path = connection_record.info.get("gcrl_hpo_path")
    if path is not None:
        connection_record.info["gcrl_hpo_file"] = _file_identity(path)


def _sqlite_on_checkout(dbapi_connection: Any, connection_record: Any, connection_proxy: Any) -> None:
    # A pooled connection keeps a deleted (or replaced) file's inode open, and would go on writing into it unseen:
    # hand out a connection only while its file is still the one at the path. Otherwise the pool opens a new one,
    # which fails (the file is opened mode=rw, never created), and the caller gets the error.
    path = connection_record.info.get("gcrl_hpo_path")
    if path is not None and _file_identity(path) != connection_record.info.get("gcrl_hpo_file"):
        raise sqlalchemy.exc.DisconnectionError(f"the SQLite file {path} was deleted or replaced")


def _install_sqlite_hooks(engine: sqlalchemy.Engine) -> None:
    if not sqlalchemy.event.contains(engine, "begin", _sqlite_on_begin):
        path = engine.url.database
        if path and path != ":memory:":

            def remember_path(dbapi_connection: Any, connection_record: Any) -> None:
                connection_record.info["gcrl_hpo_path"] = os.path.abspath(path)
                _sqlite_on_connect_record(dbapi_connection, connection_record)

            sqlalchemy.event.listen(engine, "connect", remember_path)
            sqlalchemy.event.listen(engine, "checkout", _sqlite_on_checkout)
        sqlalchemy.event.listen(engine, "connect", _sqlite_on_connect)
        sqlalchemy.event.listen(engine, "begin", _sqlite_on_begin)
    # Connections opened while Optuna set the tables up lack the hooks: start over with fresh ones.
    engine.dispose()


class _Storage(RDBStorage):
    """An :class:`optuna.storages.RDBStorage` that rides out outages and keeps the SQLite transaction hooks when it is
    pickled.

    Every storage method Optuna's studies, the trial queue and the heartbeats call (:data:`_RIDDEN_OUT`) is retried
    through a lost connection for up to :attr:`outage_seconds` (:func:`~gcrl_hpo.storage.outages.ride_out`); any other
    error is raised at once.
    """

    outage_seconds: float = DEFAULT_OUTAGE_SECONDS

    def __setstate__(self, state: dict[Any, Any]) -> None:
        super().__setstate__(state)
        if self.engine.dialect.name == "sqlite":
            _install_sqlite_hooks(self.engine)

    def _get_best_trial_id(self, study_id: int, direction: StudyDirection) -> int:
        """What ``study.best_trial`` (and optuna-dashboard) asks for: in a study of gcrl-hpo's trials, the best by
        gcrl-hpo's rule (``schema.best``: ties by mean R_dist, then config index); in any other, Optuna's."""
        complete = self.get_all_trials(study_id, deepcopy=False, states=(TrialState.COMPLETE,))
        if (
            direction == StudyDirection.MAXIMIZE
            and complete
            and all(TrialAttr.CONFIG_INDEX in trial.user_attrs for trial in complete)
        ):
            return storage_trial_id(pick_best(complete))
        return super()._get_best_trial_id(study_id, direction)


# BaseStorage's methods, RDBStorage's heartbeat methods and the stale-trial query optuna.storages.fail_stale_trials
# makes. A write whose commit reached the server just before the connection dropped can be repeated; the queue is
# built for that (a repeated claim finds its trial RUNNING and moves on; the readers use a configuration's earliest
# COMPLETE trial).
_RIDDEN_OUT = (
    "create_new_study", "delete_study", "set_study_user_attr", "set_study_system_attr", "get_study_id_from_name",
    "get_study_name_from_id", "get_study_directions", "get_study_user_attrs", "get_study_system_attrs",
    "get_all_studies", "create_new_trial", "set_trial_param", "get_trial_id_from_study_id_trial_number",
    "get_trial_number_from_id", "get_trial_param", "set_trial_state_values", "set_trial_intermediate_value",
    "set_trial_user_attr", "set_trial_system_attr", "get_trial", "get_all_trials", "get_n_trials", "get_best_trial",
    "get_trial_params", "get_trial_user_attrs", "get_trial_system_attrs", "check_trial_is_updatable",
    "record_heartbeat", "_get_stale_trial_ids",
    # What Optuna's _CachedStorage (the wrapper optuna.load_study puts around it) calls directly:
    "_get_trials", "_create_new_trial", "_get_best_trial_id", "_set_trial_param",
)  # fmt: skip
_riding = threading.local()  # set while this thread is inside a ridden-out call: nested calls are not retried twice


@contextmanager
def storage_fail_fast() -> Iterator[None]:
    """Within the ``with``, this thread's storage calls are tried once, not ridden out (a snapshot write that should
    not hold training up through an outage); other threads (the heartbeats) go on riding out."""
    previous = getattr(_riding, "fail_fast", False)
    _riding.fail_fast = True
    try:
        yield
    finally:
        _riding.fail_fast = previous


def _ridden_out(name: str) -> Callable[..., Any]:
    method = _Storage.__dict__.get(name) or getattr(RDBStorage, name)  # _Storage's own override, else Optuna's

    @functools.wraps(method)
    def call(self: _Storage, *args: Any, **kwargs: Any) -> Any:
        with storage_call():  # a stop signal is raised after the call, not inside it
            if getattr(_riding, "active", False) or getattr(_riding, "fail_fast", False):
                return method(self, *args, **kwargs)

            def once() -> Any:
                _riding.active = True
                try:
                    return method(self, *args, **kwargs)
                finally:
                    _riding.active = False

            return ride_out(once, self.url, self.outage_seconds, name, between=interrupt_point)

    return call


for _name in _RIDDEN_OUT:
    setattr(_Storage, _name, _ridden_out(_name))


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
        clean.user_attrs = _config_user_attrs(trial.user_attrs)
        clean.system_attrs = _copyable_system_attrs(trial.system_attrs)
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


def _config_user_attrs(user_attrs: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in user_attrs.items() if key not in _RESULT_USER_ATTRS}


def _copyable_system_attrs(system_attrs: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in system_attrs.items() if not key.startswith(_TRIAL_ONLY_SYSTEM_PREFIXES)}


def _setup_collision(err: BaseException | None) -> bool:
    """Whether ``err`` is one process's table set-up colliding with another's on a new storage."""
    if isinstance(err, sqlalchemy.exc.IntegrityError):
        return True
    return isinstance(err, sqlalchemy.exc.ProgrammingError) and "already exists" in str(err.orig)


def open_storage(
    url: str | None = None,
    heartbeat_interval: int = DEFAULT_HEARTBEAT_INTERVAL,
    grace_period: int | None = None,
    max_retry: int = DEFAULT_MAX_RETRY,
    create: bool = True,
    outage_seconds: float = DEFAULT_OUTAGE_SECONDS,
) -> RDBStorage:
    """Open the Optuna RDB at ``url`` (resolved by :func:`~gcrl_hpo.storage.urls.resolve_storage_url`).

    Args:
        url: a storage URL or SQLite path; ``None``: ``$GCRL_HPO_STORAGE`` or the default SQLite file.
        create: make the storage (SQLite file, Optuna's tables) if it is not there. Read-only commands (status,
            list, analyze, report, diagnose, worker, dashboard) pass ``False``: a storage that does not exist yet is
            then an error naming it, never a new empty one.
        heartbeat_interval: seconds between heartbeats of claimed trials (a positive integer).
        grace_period: seconds without a heartbeat after which a RUNNING trial is stale; default
            ``DEFAULT_GRACE_FACTOR × heartbeat_interval``. Must exceed ``heartbeat_interval``.
        max_retry: how many times a stale trial's configuration is re-enqueued (:class:`RetryStaleTrial`).
        outage_seconds: how long each later storage call is retried through a lost connection before it raises
            :class:`~gcrl_hpo.storage.outages.StorageOutageError` (the attribute ``outage_seconds`` of the storage
            returned; 0: never retried). Opening itself is not retried: an unreachable storage is an error at once.

    The storage is checked before anything is written: PostgreSQL must answer within
    :data:`POSTGRES_CONNECT_TIMEOUT` seconds; a SQLite file's folder must exist or be creatable and an existing file
    must be an (Optuna) SQLite database. SQLite connections wait up to :data:`SQLITE_BUSY_TIMEOUT` seconds for
    another process's lock, use WAL journaling and ``BEGIN IMMEDIATE`` transactions (see the module docstring).

    Raises:
        StorageUnreachableError: the storage cannot be reached or is not a usable storage (the message names the
            masked URL, the reason and the fix).
        StorageError: the storage was made by an incompatible Optuna version.
        ValueError: invalid heartbeat settings.
    """
    resolved = resolve_storage_url(url)
    if not isinstance(heartbeat_interval, int) or heartbeat_interval < 1:
        raise ValueError(f"heartbeat_interval={heartbeat_interval!r}: must be a positive integer (seconds)")
    if grace_period is None:
        grace_period = DEFAULT_GRACE_FACTOR * heartbeat_interval
    if not isinstance(grace_period, int) or grace_period <= heartbeat_interval:
        raise ValueError(
            f"grace_period={grace_period!r}: must be an integer > heartbeat_interval={heartbeat_interval} (seconds)"
        )
    kind = storage_kind(resolved)
    password: str | None = None
    if kind == "sqlite":
        path = sqlite_path(resolved)
        # isolation_level=None: the driver opens no transactions of its own; _sqlite_on_begin opens them.
        engine_kwargs: dict[str, Any] = {"connect_args": {"timeout": SQLITE_BUSY_TIMEOUT, "isolation_level": None}}
        if path is not None:
            _check_sqlite_file(resolved, path, create)
            if not path.exists():
                sqlite3.connect(path).close()  # the new, empty file; from here on it is only ever opened, not created
            engine_kwargs = {"creator": _OpenExistingSqlite(str(path.resolve()))}
        fix = _FIX_SQLITE
    else:
        password = sqlalchemy.engine.make_url(resolved).password
        engine_kwargs = {
            "connect_args": {"connect_timeout": POSTGRES_CONNECT_TIMEOUT, "application_name": "gcrl-hpo"},
            # Workers train for a long time between storage calls; a dropped connection is replaced, not an error.
            "pool_pre_ping": True,
        }
        fix = _FIX_POSTGRES
    try:
        if not create and kind != "sqlite":
            _check_postgres_tables(resolved, engine_kwargs, password)
        for attempt in range(_CREATE_ATTEMPTS):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ExperimentalWarning)
                    storage = _Storage(
                        resolved,
                        engine_kwargs=engine_kwargs,
                        heartbeat_interval=heartbeat_interval,
                        grace_period=grace_period,
                        heartbeat_stale_trial_callback=RetryStaleTrial(max_retry=max_retry),
                        skip_table_creation=not create,
                    )
                break
            except (
                sqlalchemy.exc.IntegrityError,
                sqlalchemy.exc.ProgrammingError,
                optuna.exceptions.StorageInternalError,
            ) as err:
                # Two processes opening one new storage at once (two creators, or a reader while the creator is still
                # at it): Optuna's table set-up and alembic stamp in one collide with the other's (alembic_version's
                # unique row, its table's type, or a table the other created first: "relation ... already exists").
                # The tables exist now; open it again.
                collided = _setup_collision(err) or _setup_collision(err.__cause__)
                if not collided or attempt == _CREATE_ATTEMPTS - 1:
                    raise
                time.sleep(0.2 * (attempt + 1))
    except RuntimeError as err:  # Optuna's table-schema version check
        raise StorageError(f"the Optuna storage {mask_password(resolved)} cannot be used: {cause_text(err)}") from None
    except ImportError as err:
        raise _unreachable(resolved, cause_text(err), "pip install 'psycopg[binary]'", password) from None
    except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError, OSError) as err:
        cause = err.__cause__ if isinstance(err, optuna.exceptions.StorageInternalError) and err.__cause__ else err
        raise _unreachable(resolved, cause_text(cause), fix, password) from None
    if kind == "sqlite":
        _install_sqlite_hooks(storage.engine)
    storage.outage_seconds = outage_seconds
    return storage


# ---------------------------------------------------------------------------------------------------------------------
# Heartbeats


def _heartbeat_enabled(storage: BaseStorage) -> bool:
    get_interval = getattr(storage, "get_heartbeat_interval", None)
    return get_interval is not None and get_interval() is not None


def record_heartbeats(storage: BaseStorage, trial_ids: Iterable[int]) -> None:
    """Record one heartbeat now for each trial (a no-op on a storage without heartbeats)."""
    if not _heartbeat_enabled(storage):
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
            interval = storage.get_heartbeat_interval() if _heartbeat_enabled(storage) else None  # type: ignore[attr-defined]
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
    callback = storage.get_heartbeat_stale_trial_callback() if _heartbeat_enabled(storage) else None
    # Under the landscape's lock: between failing a trial and enqueuing its copy, a manager must not see the
    # configuration without a live trial (and enqueue it a second time).
    with _study_lock(storage, study.study_name), warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)
        if isinstance(callback, RetryStaleTrial):
            with callback.collect() as numbers:
                optuna.storages.fail_stale_trials(study)
            return sorted(numbers)
        optuna.storages.fail_stale_trials(study)
    return []


def _study_lock(storage: BaseStorage, study_name: str) -> Any:
    """The manager lock of the landscape ``study_name`` belongs to (:func:`~gcrl_hpo.storage.locks.landscape_lock`);
    no lock for a study of no landscape."""
    parsed = parse_study_name(study_name)
    return landscape_lock(storage, parsed[0]) if parsed is not None else contextlib.nullcontext()


# ---------------------------------------------------------------------------------------------------------------------
# The trial queue


def claim_waiting_trials(
    storage: BaseStorage,
    study_id: int,
    max_trials: int,
    group: Callable[[FrozenTrial], Hashable] | None = None,
) -> list[int]:
    """Move up to ``max_trials`` WAITING trials of the study to RUNNING for this worker; return their trial ids.

    Trials are tried in trial-number order. Each claim goes through ``storage.set_trial_state_values(trial_id,
    RUNNING)``, which succeeds for exactly one of any number of concurrent claimants (see the module docstring); a lost
    race (``False``, or ``UpdateFinishedTrialError`` when the trial finished meanwhile) moves on to the next WAITING
    trial. No trial is ever created: an empty list means nothing waits.

    A heartbeat is recorded for a trial just *before* the claim as well as after it, so a worker killed between the
    two still leaves a trial that :func:`fail_stale` will return to the queue (Optuna never fails a RUNNING trial
    that has no heartbeat at all). If the claim is interrupted (Ctrl-C), the trials already claimed are released.

    With ``group`` (a function of a WAITING trial), only trials whose ``group(trial)`` equals the first claimed
    trial's are claimed: a worker's batch then holds only configurations that can train as one model (e.g. of one
    network shape); the others stay WAITING for the next claim.
    """
    if max_trials < 1:
        return []
    heartbeat = _heartbeat_enabled(storage)
    claimed: list[int] = []
    first_key: Hashable = None
    try:
        for trial in storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.WAITING,)):
            if len(claimed) >= max_trials:
                break
            key = group(trial) if group is not None else None
            if claimed and key != first_key:
                continue
            trial_id = storage_trial_id(trial)
            if heartbeat:
                storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
            try:
                if not storage.set_trial_state_values(trial_id, TrialState.RUNNING):
                    continue
            except UpdateFinishedTrialError:
                continue
            if not claimed:
                first_key = key
            claimed.append(trial_id)
            if heartbeat:
                storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
    except BaseException:
        if claimed:
            try:
                release_trials(storage, study_id, claimed, reason="claim interrupted")
            except Exception as err:  # noqa: BLE001 - the original error matters more; fail_stale recovers them
                _logger.warning("could not release %d claimed trials: %s", len(claimed), cause_text(err))
        raise
    return claimed


def release_trials(
    storage: BaseStorage, study_id: int, trial_ids: Iterable[int], reason: str = "released by its worker"
) -> list[int]:
    """Give claimed RUNNING trials back to the queue (e.g. on Ctrl-C); return the trial ids of the WAITING copies.

    Optuna has no RUNNING → WAITING transition, so each trial is marked (user attribute ``released`` =
    ``{"reason": ...}``), set to FAIL, and a WAITING copy is enqueued with the same params, distributions,
    configuration attributes and latest training snapshot (``snapshot``, read after the worker wrote its last one),
    and the system attribute ``gcrl_hpo.released_from`` = the released trial's number
    (Optuna's retry history is carried over, a release does not count as a retry). A trial that is no longer RUNNING
    (it completed, or another worker already failed it as stale and enqueued its copy) is left alone, so a
    configuration is never queued twice.
    """
    trial_ids = list(trial_ids)
    if not trial_ids:
        return []
    copies: list[int] = []
    # Under the landscape's lock, as in fail_stale: no manager sees a released configuration before its copy exists.
    with _study_lock(storage, storage.get_study_name_from_id(study_id)):
        for trial_id in trial_ids:
            copy = _release_one(storage, study_id, trial_id, reason)
            if copy is not None:
                copies.append(copy)
    return copies


def _release_one(storage: BaseStorage, study_id: int, trial_id: int, reason: str) -> int | None:
    """Release one trial (see :func:`release_trials`); the WAITING copy's trial id, or ``None`` when it was no
    longer RUNNING."""
    trial = storage.get_trial(trial_id)
    if trial.state != TrialState.RUNNING:
        return None
    try:
        storage.set_trial_user_attr(trial_id, RELEASED_ATTR, {"reason": reason})
        if not storage.set_trial_state_values(trial_id, TrialState.FAIL):
            return None
    except UpdateFinishedTrialError:
        return None
    system_attrs = _copyable_system_attrs(trial.system_attrs)
    system_attrs[RELEASED_FROM_ATTR] = trial.number
    template = optuna.trial.create_trial(
        state=TrialState.WAITING,
        params=trial.params,
        distributions=trial.distributions,
        user_attrs=_config_user_attrs(trial.user_attrs),
        system_attrs=system_attrs,
    )
    return storage.create_new_trial(study_id, template_trial=template)
