"""Storage outages are weather: telling a lost connection from a real error, naming its cause, and riding it out.

A PostgreSQL restart or failover, a dropped network path or a busy SQLite file makes a storage call fail for a while
and then work again. :func:`ride_out` retries such a call with capped exponential backoff and jitter for up to a bounded
time, logging once when the storage goes away and once when it is back. Past the bound it raises
:class:`StorageOutageError`, whose message names the masked URL, the driver's own error and how long it was retried;
the CLI exits with :data:`STORAGE_OUTAGE_EXIT_CODE`. Any other error (a missing table, a corrupt SQLite file, a
finished trial, an unknown study) is raised at once: retrying cannot fix it.

Optuna wraps the driver's error in its own (``StorageInternalError: An exception is raised during the commit…``);
:func:`cause_text` digs the driver's message out.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Callable
from typing import TypeVar

import sqlalchemy.exc

from gcrl_hpo.storage.urls import StorageError, mask_password

__all__ = [
    "DEFAULT_OUTAGE_SECONDS",
    "STORAGE_OUTAGE_EXIT_CODE",
    "StorageBrokenError",
    "StorageOutageError",
    "cause_text",
    "is_broken_storage",
    "is_outage",
    "ride_out",
]

DEFAULT_OUTAGE_SECONDS = 300
"""How long a storage call is retried through an outage before the process gives up (``[worker]
storage_outage_seconds``)."""
STORAGE_OUTAGE_EXIT_CODE = 75
"""The exit code of a command that gave up on an unreachable storage (sysexits' EX_TEMPFAIL: try again later)."""
BACKOFF = (0.5, 15.0)
"""The first retry's delay and the cap of the doubling delays (seconds; each drawn ±25 %)."""

_logger = logging.getLogger("gcrl_hpo.storage")
_T = TypeVar("_T")

# SQLite's OperationalError covers both weather ("database is locked") and damage ("no such table", "disk image is
# malformed", "unable to open database file" for a deleted file): only these messages are retried.
_SQLITE_TRANSIENT = ("database is locked", "database table is locked")


class StorageOutageError(StorageError):
    """The storage stayed unreachable for longer than the outage bound."""

    exit_code = STORAGE_OUTAGE_EXIT_CODE


class StorageBrokenError(StorageError):
    """The storage answers, but is broken: its SQLite file was deleted, truncated or corrupted, its tables are gone."""


def _chain(error: BaseException) -> list[BaseException]:
    """``error``, its cause, its cause's cause, … (each once)."""
    out: list[BaseException] = []
    current: BaseException | None = error
    while current is not None and current not in out:
        out.append(current)
        current = current.__cause__ or current.__context__
    return out


def _driver_error(error: BaseException) -> sqlalchemy.exc.DBAPIError | None:
    return next((e for e in _chain(error) if isinstance(e, sqlalchemy.exc.DBAPIError)), None)


def is_outage(error: BaseException) -> bool:
    """Whether ``error`` (or what it wraps) is a lost or refused connection, or a SQLite lock: worth retrying."""
    dbapi = _driver_error(error)
    if dbapi is None:
        return False
    if dbapi.connection_invalidated or isinstance(dbapi, sqlalchemy.exc.InterfaceError):
        return True
    if not isinstance(dbapi, sqlalchemy.exc.OperationalError):
        return False
    if type(dbapi.orig).__module__.startswith("sqlite3"):
        return any(text in str(dbapi.orig) for text in _SQLITE_TRANSIENT)
    return True  # psycopg's OperationalError: refused, closed, terminated by the administrator, timed out


def is_broken_storage(error: BaseException) -> bool:
    """Whether ``error`` (or what it wraps) is the database's own error that is not an outage: a missing table, a
    corrupt or deleted SQLite file. Retrying cannot fix it."""
    return _driver_error(error) is not None and not is_outage(error)


def cause_text(error: BaseException) -> str:
    """One line: the driver's message when ``error`` wraps one (not Optuna's generic wrapper), else ``error``'s."""
    dbapi = _driver_error(error)
    cause: BaseException = dbapi.orig if dbapi is not None and dbapi.orig is not None else error
    return " ".join(str(cause).split()) or type(cause).__name__


def _delays(seed: float) -> Callable[[int], float]:
    first, cap = BACKOFF
    rng = random.Random(seed)
    return lambda attempt: min(cap, first * 2**attempt) * rng.uniform(0.75, 1.25)


def ride_out(
    call: Callable[[], _T],
    url: str,
    seconds: float,
    what: str = "a storage call",
    between: Callable[[], None] | None = None,
) -> _T:
    """``call()``, retried while it fails with an outage (:func:`is_outage`) for up to ``seconds`` seconds;
    ``between()`` before each wait (it may raise, e.g. a stop requested meanwhile).

    Raises:
        StorageOutageError: still failing after ``seconds`` (its message names the URL, the cause and the retries).
    """
    try:
        return call()
    except Exception as first_error:
        if not is_outage(first_error) or seconds <= 0:
            raise
        error: BaseException = first_error
    start = time.monotonic()
    delay = _delays(start)
    _logger.warning(
        "storage %s unreachable (%s); retrying %s for up to %.0f s",
        mask_password(url),
        cause_text(error),
        what,
        seconds,
    )
    attempt = 0
    while True:
        if between is not None:
            between()
        wait = delay(attempt)
        if time.monotonic() - start + wait >= seconds:
            break
        time.sleep(wait)
        attempt += 1
        try:
            result = call()
        except Exception as err:
            if not is_outage(err):
                raise
            error = err
            continue
        _logger.warning("storage %s is back after %.0f s", mask_password(url), time.monotonic() - start)
        return result
    raise StorageOutageError(
        f"the storage {mask_password(url)} stayed unreachable for {time.monotonic() - start:.0f} s ({what} tried "
        f"{attempt + 1} times): {cause_text(error)}. Fix: bring the database back (or check the network to it) and run "
        "the command again: stored work is kept, and claimed trials return to the queue after the grace period. A "
        "longer outage can be waited out with [worker] storage_outage_seconds"
    ) from None
