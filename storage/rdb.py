"""The Optuna RDB: opening it (fast, with a clear error), and riding out outages.

:func:`open_storage` returns a checked ``optuna.storages.RDBStorage`` with heartbeats enabled and the stale-trial retry
of :mod:`gcrl_hpo.storage.heartbeats` installed; the trial queue on top of it is :mod:`gcrl_hpo.storage.trial_queue`.
Every SQLite transaction is ``BEGIN IMMEDIATE`` (the write lock is taken before the read; the hooks are
:mod:`gcrl_hpo.storage.sqlite_hooks`), which gives a claim on SQLite the read-check-write atomicity PostgreSQL's row
lock gives it (see the queue's docstring).
"""

from __future__ import annotations

import functools
import logging
import sqlite3
import threading
import time
import urllib.parse
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import sqlalchemy
import sqlalchemy.exc
from optuna.exceptions import ExperimentalWarning
from optuna.storages import RDBStorage
from optuna.study import StudyDirection
from optuna.trial import TrialState

from gcrl_hpo.storage.heartbeats import (
    DEFAULT_GRACE_FACTOR,
    DEFAULT_HEARTBEAT_INTERVAL,
    DEFAULT_MAX_RETRY,
    RetryStaleTrial,
)
from gcrl_hpo.storage.interruption import interrupt_point, storage_call
from gcrl_hpo.storage.outages import DEFAULT_OUTAGE_SECONDS, cause_text, ride_out
from gcrl_hpo.storage.schema.attributes import TrialAttr
from gcrl_hpo.storage.schema.best import pick_best
from gcrl_hpo.storage.sqlite_hooks import install_sqlite_hooks
from gcrl_hpo.storage.trial_ids import storage_trial_id
from gcrl_hpo.storage.urls import StorageError, mask_password, resolve_storage_url, sqlite_path, storage_kind

__all__ = [
    "POSTGRES_CONNECT_TIMEOUT",
    "SQLITE_BUSY_TIMEOUT",
    "StorageMissingError",
    "StorageUnreachableError",
    "open_storage",
    "storage_fail_fast",
]

_logger = logging.getLogger(__name__)

#: Seconds a PostgreSQL connection attempt may take before the storage counts as unreachable.
POSTGRES_CONNECT_TIMEOUT = 5
#: Tries to open a new storage whose tables another process is creating at the same moment.
_CREATE_ATTEMPTS = 3
#: Seconds a SQLite connection waits for another process's write lock (several local workers share one file).
SQLITE_BUSY_TIMEOUT = 60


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
    _check_sqlite_folder(url, path, create)
    if not path.exists() or _is_empty_file(url, path, create):
        return
    tables = _sqlite_tables(url, path)
    if tables and not {"studies", "version_info"} & tables:
        raise _unreachable(
            url,
            f"{path} is a SQLite database of another application (tables: {', '.join(sorted(tables)[:5])})",
            "point --storage at a new file or an Optuna storage",
        )
    if not tables and not create:
        raise _unreachable(url, f"{path} is an empty SQLite database, not an Optuna storage", _FIX_MISSING)


def _check_sqlite_folder(url: str, path: Path, create: bool) -> None:
    """Refuse a missing file (``create=False``), a folder that cannot be made or is not one, or a folder at ``path``;
    with ``create``, make the folder."""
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


def _is_empty_file(url: str, path: Path, create: bool) -> bool:
    """Whether the existing file at ``path`` is empty (SQLite makes it a database); refused with ``create=False``."""
    try:
        if path.stat().st_size == 0:
            if not create:
                raise _unreachable(url, f"{path} is an empty file, not an Optuna storage", _FIX_MISSING)
            return True
    except OSError as err:
        raise _unreachable(url, f"cannot read {path} ({cause_text(err)})", _FIX_SQLITE) from None
    return False


def _sqlite_tables(url: str, path: Path) -> set[str]:
    """The table names of the SQLite database at ``path``; refused if it is not a readable SQLite database."""
    # Only SQLite itself touches the file. Opening and closing it with plain file I/O (e.g. to read the magic header)
    # would drop this process's POSIX locks on it while its own SQLite connections are open: another process could
    # then take itself for the last user of the WAL and delete it under those connections, and the next connection
    # here would see "database disk image is malformed". A plain connection that only reads (not ``mode=ro``, which
    # may read the WAL without the shared wal-index) writes nothing.
    try:
        connection = sqlite3.connect(path, timeout=5)
        try:
            return {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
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


@dataclass(frozen=True)
class _OpenExistingSqlite:
    """Connect to the SQLite file at ``path`` without ever creating it (URI ``mode=rw``): a storage file deleted
    under a running process makes its next storage call fail ("unable to open database file"), never a new empty
    storage. A dataclass, not a lambda, so the storage still pickles."""

    path: str

    def __call__(self) -> sqlite3.Connection:
        # isolation_level=None: the driver opens no transactions of its own; sqlite_on_begin opens them.
        # check_same_thread=False: pooled connections serve the heartbeat thread too (SQLAlchemy's default for files).
        return sqlite3.connect(
            f"file:{urllib.parse.quote(self.path)}?mode=rw",
            uri=True,
            timeout=SQLITE_BUSY_TIMEOUT,
            isolation_level=None,
            check_same_thread=False,
        )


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
            install_sqlite_hooks(self.engine)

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
    grace_period = _checked_grace_period(heartbeat_interval, grace_period)
    kind = storage_kind(resolved)
    engine_kwargs, fix = _engine_kwargs(resolved, kind, create)
    password = sqlalchemy.engine.make_url(resolved).password if kind != "sqlite" else None
    try:
        if not create and kind != "sqlite":
            _check_postgres_tables(resolved, engine_kwargs, password)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExperimentalWarning)
            storage = _open_racing_creators(
                resolved,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat_interval,
                grace_period=grace_period,
                heartbeat_stale_trial_callback=RetryStaleTrial(max_retry=max_retry),
                skip_table_creation=not create,
            )
    except RuntimeError as err:  # Optuna's table-schema version check
        raise StorageError(f"the Optuna storage {mask_password(resolved)} cannot be used: {cause_text(err)}") from None
    except ImportError as err:
        raise _unreachable(resolved, cause_text(err), "pip install 'psycopg[binary]'", password) from None
    except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError, OSError) as err:
        cause = err.__cause__ if isinstance(err, optuna.exceptions.StorageInternalError) and err.__cause__ else err
        raise _unreachable(resolved, cause_text(cause), fix, password) from None
    if kind == "sqlite":
        install_sqlite_hooks(storage.engine)
    storage.outage_seconds = outage_seconds
    return storage


def _checked_grace_period(heartbeat_interval: int, grace_period: int | None) -> int:
    """The grace period (default ``DEFAULT_GRACE_FACTOR × heartbeat_interval``), both settings checked."""
    if not isinstance(heartbeat_interval, int) or heartbeat_interval < 1:
        raise ValueError(f"heartbeat_interval={heartbeat_interval!r}: must be a positive integer (seconds)")
    if grace_period is None:
        grace_period = DEFAULT_GRACE_FACTOR * heartbeat_interval
    if not isinstance(grace_period, int) or grace_period <= heartbeat_interval:
        raise ValueError(
            f"grace_period={grace_period!r}: must be an integer > heartbeat_interval={heartbeat_interval} (seconds)"
        )
    return grace_period


def _engine_kwargs(resolved: str, kind: str, create: bool) -> tuple[dict[str, Any], str]:
    """SQLAlchemy's engine arguments for the storage, and the fix an unreachable one's error names.

    A SQLite file is checked (and made, empty, with ``create``) here: from then on it is only ever opened."""
    if kind != "sqlite":
        engine_kwargs = {
            "connect_args": {"connect_timeout": POSTGRES_CONNECT_TIMEOUT, "application_name": "gcrl-hpo"},
            # Workers train for a long time between storage calls; a dropped connection is replaced, not an error.
            "pool_pre_ping": True,
        }
        return engine_kwargs, _FIX_POSTGRES
    path = sqlite_path(resolved)
    if path is None:  # in memory
        # isolation_level=None: the driver opens no transactions of its own; sqlite_on_begin opens them.
        return {"connect_args": {"timeout": SQLITE_BUSY_TIMEOUT, "isolation_level": None}}, _FIX_SQLITE
    _check_sqlite_file(resolved, path, create)
    if not path.exists():
        sqlite3.connect(path).close()
    return {"creator": _OpenExistingSqlite(str(path.resolve()))}, _FIX_SQLITE


def _open_racing_creators(url: str, **kwargs: Any) -> RDBStorage:
    """``_Storage(url, **kwargs)``, opened again where another process was creating the same new storage at once.

    Two creators, or a reader while the creator is still at it: Optuna's table set-up and alembic stamp in one
    collide with the other's (alembic_version's unique row, its table's type, or a table the other created first:
    "relation ... already exists"). The tables exist then; the next attempt opens them."""
    for attempt in range(_CREATE_ATTEMPTS - 1):
        try:
            return _Storage(url, **kwargs)
        except (
            sqlalchemy.exc.IntegrityError,
            sqlalchemy.exc.ProgrammingError,
            optuna.exceptions.StorageInternalError,
        ) as err:
            if not (_setup_collision(err) or _setup_collision(err.__cause__)):
                raise
            time.sleep(0.2 * (attempt + 1))
    return _Storage(url, **kwargs)
