"""Where the storage is: the Optuna RDB URL and the artifact store URI, resolved the same way by every command.

Resolution order (first that is set wins):

============  ==========================  ============================  ===============================================
what          argument                    environment                   default
============  ==========================  ============================  ===============================================
RDB           ``--storage URL``           ``GCRL_HPO_STORAGE``          ``sqlite:///<cwd>/gcrl-hpo-data/gcrl_hpo.db``
artifacts     ``--artifacts URI``         ``GCRL_HPO_ARTIFACTS``        ``<cwd>/gcrl-hpo-data/artifacts``
============  ==========================  ============================  ===============================================

The default data folder ``gcrl-hpo-data/`` of the working directory is a data folder, never a source folder: the
folder ``storage/`` is, inside the repository, the storage layer's own package (``storage/schema/``). A
landscape lives with the project it was run from (``gcrl-hpo run`` again in the same folder resumes it), which a
per-user folder such as ``$XDG_DATA_HOME`` would not give. Where only
``storage/gcrl_hpo.db`` or ``storage/artifacts`` exists (:data:`LEGACY_SQLITE_FILE`, :data:`LEGACY_ARTIFACT_DIR`), that
path is used instead, each on its own, so landscapes stored there resume and read.

Accepted RDB URLs:

* ``sqlite:///relative/path.db``, ``sqlite:////absolute/path.db`` or a plain file path (``storage/x.db``): a SQLite
  file for one machine; relative paths are made absolute against the working directory, so the URL means the same
  file to every process it is handed to. ``sqlite:///:memory:`` is accepted for tests.
* ``postgresql://user:password@host:port/db`` (also ``postgres://`` and ``postgresql+psycopg://``): PostgreSQL for
  several workers and machines, always through psycopg 3 (the URL is rewritten to ``postgresql+psycopg://``).

Accepted artifact URIs: a filesystem path (or ``file:///path``), made absolute; or ``s3://bucket[/prefix]``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from urllib.parse import urlsplit

from gcrl_hpo.errors import GcrlHpoError

__all__ = [
    "ARTIFACTS_ENV",
    "DEFAULT_ARTIFACT_DIR",
    "DEFAULT_DATA_DIR",
    "DEFAULT_SQLITE_FILE",
    "LEGACY_ARTIFACT_DIR",
    "LEGACY_SQLITE_FILE",
    "STORAGE_ENV",
    "StorageError",
    "StorageUrlError",
    "mask_password",
    "resolve_artifact_uri",
    "resolve_storage_url",
    "sqlite_path",
    "storage_kind",
]

#: Environment variable naming the Optuna RDB URL when ``--storage`` is not given.
STORAGE_ENV = "GCRL_HPO_STORAGE"
#: Environment variable naming the artifact store when ``--artifacts`` is not given.
ARTIFACTS_ENV = "GCRL_HPO_ARTIFACTS"
#: The default data folder, relative to the working directory.
DEFAULT_DATA_DIR = Path("gcrl-hpo-data")
#: The default SQLite file, relative to the working directory.
DEFAULT_SQLITE_FILE = DEFAULT_DATA_DIR / "gcrl_hpo.db"
#: The default artifact folder, relative to the working directory.
DEFAULT_ARTIFACT_DIR = DEFAULT_DATA_DIR / "artifacts"
#: The defaults before ``gcrl-hpo-data/``: still used where they exist and the new ones do not.
LEGACY_SQLITE_FILE = Path("storage") / "gcrl_hpo.db"
LEGACY_ARTIFACT_DIR = Path("storage") / "artifacts"


def _default(new: Path, legacy: Path) -> Path:
    """``<cwd>/new``, unless only the legacy default exists there (then ``<cwd>/legacy``)."""
    here = Path.cwd()
    return here / legacy if not (here / new).exists() and (here / legacy).exists() else here / new


_POSTGRES_SCHEMES = ("postgresql", "postgres", "postgresql+psycopg")
_SCHEME = re.compile(r"^(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://")
# A path that starts like a storage URL with its "://" mistyped ("postgresql//host/db", "sqlite:/x.db").
_URL_TYPO = re.compile(r"^(?P<scheme>sqlite|postgres(?:ql)?(?:\+psycopg)?|mysql)(?::|//|:/)", re.IGNORECASE)
_PASSWORD = re.compile(r"^(?P<head>[A-Za-z][A-Za-z0-9+.-]*://[^:/@]*):(?P<password>[^@]*)@")


class StorageError(GcrlHpoError):
    """Base of the storage layer's user-fixable errors (unreachable RDB, bad URL, artifact problems, schema)."""


class StorageUrlError(StorageError, ValueError):
    """A storage URL or artifact URI is not one gcrl-hpo can use; the message names it and the accepted forms."""


def mask_password(url: str) -> str:
    """``url`` with its password (if any) replaced by ``***``, for messages and logs."""
    return _PASSWORD.sub(lambda m: f"{m.group('head')}:***@", url)


def without_password(url: str) -> tuple[str, bool]:
    """``(url without its password, whether it had one)``: a URL to print in a command that can be pasted (the
    PostgreSQL driver then reads the password from ``PGPASSWORD`` or ``~/.pgpass``)."""
    stripped = _PASSWORD.sub(lambda m: f"{m.group('head')}@", url)
    return stripped, stripped != url


def _sqlite_url(path: str) -> str:
    if path == ":memory:":
        return "sqlite:///:memory:"
    return f"sqlite:///{Path(path).expanduser().absolute()}"


def _normalise_storage_url(url: str) -> str:
    url = url.strip()
    if not url:
        raise StorageUrlError("the storage URL is empty: pass --storage URL or set GCRL_HPO_STORAGE (or unset it)")
    match = _SCHEME.match(url)
    if match is None:  # a plain path: a SQLite file, unless it is a URL with a typo
        typo = _URL_TYPO.match(url)
        if typo:
            raise StorageUrlError(
                f"storage URL {mask_password(url)!r} does not parse: it starts like a {typo.group('scheme')} URL but "
                "lacks '://'. Write postgresql://user:password@host:5432/database or sqlite:///path/to/file.db (a "
                "plain path is read as a SQLite file)"
            )
        return _sqlite_url(url)
    scheme = match.group("scheme").lower()
    rest = url[match.end() :]
    if scheme == "sqlite":
        if not rest.startswith("/"):
            raise StorageUrlError(
                f"storage URL {mask_password(url)!r}: a SQLite URL is sqlite:///relative/path.db or "
                "sqlite:////absolute/path.db (three or four slashes)"
            )
        path = rest[1:]
        if not path:
            raise StorageUrlError(f"storage URL {url!r} names no file: use sqlite:///path/to/gcrl_hpo.db")
        return _sqlite_url(path)
    if scheme in _POSTGRES_SCHEMES:
        return f"postgresql+psycopg://{rest}"
    raise StorageUrlError(
        f"storage URL {mask_password(url)!r}: unsupported scheme {scheme!r}. Use sqlite:///path/to/file.db (one "
        "machine) or postgresql://user:password@host:5432/database (several workers and machines; psycopg 3 is used)"
    )


def resolve_storage_url(url: str | None = None) -> str:
    """The Optuna RDB URL to use: ``url`` if given, else ``$GCRL_HPO_STORAGE``, else the default SQLite file
    (``gcrl-hpo-data/gcrl_hpo.db``, or ``storage/gcrl_hpo.db`` where only that one exists).

    The result is normalised: SQLite URLs carry an absolute path, PostgreSQL URLs use the ``postgresql+psycopg``
    driver. Nothing is created here (:func:`gcrl_hpo.storage.rdb.open_storage` creates a new storage's folder, and
    only when asked to). Raises :class:`StorageUrlError` for an unsupported URL or one that does not parse.
    """
    if url is None:
        url = os.environ.get(STORAGE_ENV) or None
    if url is None:
        return f"sqlite:///{_default(DEFAULT_SQLITE_FILE, LEGACY_SQLITE_FILE)}"
    return _normalise_storage_url(url)


def storage_kind(url: str) -> str:
    """``"sqlite"`` or ``"postgresql"`` for a storage URL (normalised first; plain paths are SQLite)."""
    normalised = _normalise_storage_url(url)
    return "sqlite" if normalised.startswith("sqlite:") else "postgresql"


def sqlite_path(url: str) -> Path | None:
    """The file of a SQLite URL (``None`` for ``:memory:``); raises :class:`StorageUrlError` for other URLs."""
    normalised = _normalise_storage_url(url)
    if not normalised.startswith("sqlite:///"):
        raise StorageUrlError(f"{mask_password(url)!r} is not a SQLite URL")
    rest = normalised[len("sqlite:///") :]
    return None if rest == ":memory:" else Path(rest)


def resolve_artifact_uri(uri: str | None = None) -> str:
    """The artifact store to use: ``uri`` if given, else ``$GCRL_HPO_ARTIFACTS``, else ``<cwd>/gcrl-hpo-data/artifacts``
    (or ``<cwd>/storage/artifacts`` where only that one exists).

    Filesystem paths (and ``file://`` URIs) come back as absolute paths; ``s3://bucket[/prefix]`` is kept as is.
    Nothing is created here (:func:`gcrl_hpo.storage.artifacts.open_artifact_store` creates the folder).
    """
    if uri is None:
        uri = os.environ.get(ARTIFACTS_ENV) or None
    if uri is None:
        return str(_default(DEFAULT_ARTIFACT_DIR, LEGACY_ARTIFACT_DIR))
    uri = uri.strip()
    if not uri:
        raise StorageUrlError("the artifact URI is empty: pass --artifacts URI or set GCRL_HPO_ARTIFACTS (or unset it)")
    match = _SCHEME.match(uri)
    if match is None:
        return str(Path(uri).expanduser().absolute())
    scheme = match.group("scheme").lower()
    if scheme == "file":
        path = urlsplit(uri).path
        if not path:
            raise StorageUrlError(f"artifact URI {uri!r} names no folder: use file:///absolute/folder or a path")
        return str(Path(path).absolute())
    if scheme == "s3":
        bucket = urlsplit(uri).netloc
        if not bucket:
            raise StorageUrlError(f"artifact URI {uri!r} names no bucket: use s3://bucket or s3://bucket/prefix")
        return uri
    raise StorageUrlError(
        f"artifact URI {uri!r}: unsupported scheme {scheme!r}. Use a folder path (a shared filesystem across "
        "machines) or s3://bucket/prefix (an S3-compatible store; pip install 'gcrl-hpo[s3]')"
    )
