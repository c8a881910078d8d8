"""One manager at a time per landscape: a lock that lives with the storage.

The phase transition (create a phase's study, enqueue the design, record the best and the lineage, open the next
phase) reads the storage and then writes it. Two managers doing it at the same instant (a requeued manager job beside a
user's ``run``) would both read "configuration 3 has no trial" and both enqueue it, and the design would be trained
twice. :func:`landscape_lock` makes that read-then-write exclusive:

* **PostgreSQL**: a session-level advisory lock (``pg_try_advisory_lock``) on a dedicated connection, keyed by the
  landscape's name. The server releases it when that connection ends, so a manager that dies (SIGKILL, a lost node)
  never leaves it held. Taking it rides out a database restart (up to the storage's ``outage_seconds``), as every
  other storage call does.
* **SQLite**: an exclusive ``flock`` on a sidecar file ``<database>.lock`` beside the database (the kernel releases it
  when the process dies). It is not taken on the database file itself: closing any descriptor of that file would drop
  the process's SQLite (POSIX) locks on it. An in-memory database needs no lock (one process).

A second manager waits for the first (polling with a short, jittered sleep) for up to ``wait`` seconds, then gets a
:class:`LandscapeLockTimeout` naming the landscape and what to do. Workers take the same lock to release a trial or
fail a stale one (both set a trial FAIL and then enqueue its copy: a manager must not look in between). The lock is
re-entrant within a thread.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import random
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from gcrl_hpo.storage.outages import ride_out
from gcrl_hpo.storage.schema.names import parse_study_name
from gcrl_hpo.storage.urls import StorageError, mask_password, sqlite_path, storage_kind

__all__ = ["DEFAULT_LOCK_WAIT", "LandscapeLockTimeout", "landscape_lock", "lock_key", "study_lock"]

DEFAULT_LOCK_WAIT = 600.0
"""Seconds a manager waits for another manager's phase transition before giving up."""
_POLL = (0.02, 0.2)  # seconds between tries: uniform in this range


class LandscapeLockTimeout(StorageError):
    """Another manager held the landscape's lock for longer than the wait."""


def lock_key(landscape: str) -> int:
    """The PostgreSQL advisory-lock key of ``landscape``: a signed 64-bit integer from the sha256 of its name."""
    digest = hashlib.sha256(f"gcrl-hpo landscape {landscape}".encode()).digest()
    return int.from_bytes(digest[:8], "big", signed=True)


@contextlib.contextmanager
def landscape_lock(storage: Any, landscape: str, wait: float = DEFAULT_LOCK_WAIT) -> Iterator[None]:
    """Hold ``landscape``'s manager lock in ``storage`` for the body of the ``with`` (see the module docstring).

    A storage that is not an Optuna RDB storage (Optuna's in-memory storage in a test) needs no lock.
    """
    url = getattr(storage, "url", None)
    engine = getattr(storage, "engine", None)
    if url is None or engine is None:
        yield
        return
    sqlite = storage_kind(url) == "sqlite"
    path = sqlite_path(url) if sqlite else None
    if sqlite and path is None:
        yield
        return
    key = str(path) if path is not None else f"{url} {landscape}"
    held = _held_here()
    if key in held:  # this thread holds it already (a release inside a phase transition): re-entrant
        yield
        return
    held.add(key)
    try:
        if path is not None:
            with _file_lock(path.with_name(path.name + ".lock"), landscape, url, wait):
                yield
        else:
            with _advisory_lock(engine, landscape, url, wait, getattr(storage, "outage_seconds", 0.0)):
                yield
    finally:
        held.discard(key)


_thread = threading.local()


def _held_here() -> set[str]:
    """The locks this thread holds (by database file or by URL and landscape)."""
    if not hasattr(_thread, "held"):
        _thread.held = set()
    return _thread.held


def _until_taken(try_take: Callable[[], bool], landscape: str, url: str, wait: float) -> None:
    """Call ``try_take`` until it returns ``True``; :class:`LandscapeLockTimeout` after ``wait`` seconds."""
    deadline = time.monotonic() + wait
    while not try_take():
        if time.monotonic() >= deadline:
            raise LandscapeLockTimeout(
                f"landscape {landscape!r} in {mask_password(url)}: another manager has held its lock (a phase "
                f"transition) for over {wait:.0f} s. If no other `gcrl-hpo run`/`submit` manager is alive, the lock "
                "is released by itself when its process ends; otherwise wait for it and run this command again"
            )
        time.sleep(random.uniform(*_POLL))


@contextlib.contextmanager
def _file_lock(lock_path: Path, landscape: str, url: str, wait: float) -> Iterator[None]:
    # One lock file per database; the landscapes of one SQLite file share it (transitions take milliseconds there).
    descriptor = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:

        def try_take() -> bool:
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return False
            return True

        _until_taken(try_take, landscape, url, wait)
        try:
            yield
        finally:
            fcntl.flock(descriptor, fcntl.LOCK_UN)
    finally:
        os.close(descriptor)


@contextlib.contextmanager
def _advisory_lock(engine: Any, landscape: str, url: str, wait: float, outage_seconds: float) -> Iterator[None]:
    """The advisory lock on a connection of its own. Taking it rides out a lost or refused connection (a database
    restart) for up to ``outage_seconds``, as every other storage call does, on a fresh connection each try."""
    import sqlalchemy

    key = lock_key(landscape)

    def take() -> Any:
        connection = engine.connect()
        try:

            def try_take() -> bool:
                taken = connection.execute(sqlalchemy.text("SELECT pg_try_advisory_lock(:key)"), {"key": key}).scalar()
                connection.commit()
                return bool(taken)

            _until_taken(try_take, landscape, url, wait)
        except BaseException:
            with contextlib.suppress(Exception):
                connection.invalidate()  # a broken session, or one that may hold the lock: never back to the pool
                connection.close()
            raise
        return connection

    connection = ride_out(take, url, outage_seconds, f"taking landscape {landscape!r}'s lock")
    try:
        try:
            yield
        finally:
            try:
                connection.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:key)"), {"key": key})
                connection.commit()
            except sqlalchemy.exc.SQLAlchemyError:
                # The server frees a session's advisory locks when the session ends: end it rather than pool it.
                connection.invalidate()
    finally:
        connection.close()


def study_lock(storage: Any, study_name: str) -> Any:
    """The manager lock of the landscape ``study_name`` belongs to (:func:`landscape_lock`); no lock for a study of
    no landscape. Workers take it to release a trial or fail a stale one."""
    parsed = parse_study_name(study_name)
    return landscape_lock(storage, parsed[0]) if parsed is not None else contextlib.nullcontext()
