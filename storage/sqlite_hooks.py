"""SQLite's connection hooks of an Optuna storage: WAL journaling, ``BEGIN IMMEDIATE`` transactions, and no pooled
connection to a file that was deleted or replaced under it.

:func:`install_sqlite_hooks` puts them on a storage's engine (:func:`gcrl_hpo.storage.rdb.open_storage` does, also
when a storage is unpickled).
"""

from __future__ import annotations

import os
from typing import Any

import sqlalchemy
import sqlalchemy.exc


def _sqlite_on_connect(dbapi_connection: Any, connection_record: Any) -> None:
    # WAL: readers (optuna-dashboard, analysis) never block a writer and are never blocked by one. The mode is a
    # property of the file; asking again on every connection is a no-op. (WAL needs a local filesystem, which a
    # SQLite storage needs anyway.)
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
    finally:
        cursor.close()


def sqlite_on_begin(connection: sqlalchemy.Connection) -> None:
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


def install_sqlite_hooks(engine: sqlalchemy.Engine) -> None:
    """Put the hooks on ``engine`` (once: a second call adds none) and drop the connections it has open."""
    if not sqlalchemy.event.contains(engine, "begin", sqlite_on_begin):
        path = engine.url.database
        if path and path != ":memory:":

            def remember_path(dbapi_connection: Any, connection_record: Any) -> None:
                connection_record.info["gcrl_hpo_path"] = os.path.abspath(path)
                _sqlite_on_connect_record(dbapi_connection, connection_record)

            sqlalchemy.event.listen(engine, "connect", remember_path)
            sqlalchemy.event.listen(engine, "checkout", _sqlite_on_checkout)
        sqlalchemy.event.listen(engine, "connect", _sqlite_on_connect)
        sqlalchemy.event.listen(engine, "begin", sqlite_on_begin)
    # Connections opened while Optuna set the tables up lack the hooks: start over with fresh ones.
    engine.dispose()
