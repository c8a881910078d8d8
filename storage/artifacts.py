"""The artifact store: member checkpoints, diagnostic arrays and report figures, attached to their trial or study.

``open_artifact_store(uri)`` gives an Optuna artifact store for a folder
(:class:`optuna.artifacts.FileSystemArtifactStore`; a shared filesystem across machines) or for ``s3://bucket[/prefix]``
(:class:`optuna.artifacts.Boto3ArtifactStore`, any S3-compatible service; needs ``boto3``, ``pip install
'gcrl-hpo[s3]'``; endpoint and credentials come from boto3's usual environment and config, e.g. ``AWS_ENDPOINT_URL``,
``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY`` and ``AWS_DEFAULT_REGION`` for MinIO or Ceph: nothing beyond them is
needed; messages name the bucket and the endpoint that was asked). Bytes go in through
:func:`optuna.artifacts.upload_artifact`, which records the artifact on the trial or study (system attribute
``artifacts:<id>``, listed by :func:`optuna.artifacts.get_all_artifact_meta`), and come out through
:func:`download_bytes`, which refuses anything whose sha256 is not the one recorded next to the artifact id (see
``storage/SCHEMA.md``).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO, Protocol
from urllib.parse import urlsplit

import optuna
from optuna.artifacts import Boto3ArtifactStore, FileSystemArtifactStore, download_artifact, upload_artifact
from optuna.artifacts.exceptions import ArtifactNotFound
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial

from gcrl_hpo.storage.urls import StorageError, resolve_artifact_uri

__all__ = [
    "PARTIAL_PREFIX",
    "ArtifactError",
    "AtomicFileSystemArtifactStore",
    "check_artifact_uri",
    "ArtifactStore",
    "PrefixedArtifactStore",
    "put_bytes",
    "download_bytes",
    "open_artifact_store",
    "sha256_hex",
    "upload_bytes",
]


class ArtifactStore(Protocol):
    """What Optuna's artifact functions need of a store (the shape of Optuna's own ``ArtifactStore`` protocol)."""

    def open_reader(self, artifact_id: str) -> BinaryIO: ...

    def write(self, artifact_id: str, content_body: BinaryIO) -> None: ...

    def remove(self, artifact_id: str) -> None: ...


PARTIAL_PREFIX = ".partial-"
"""The name prefix of a file being written to a folder store; it is renamed to its artifact id once complete."""


class AtomicFileSystemArtifactStore(FileSystemArtifactStore):
    """Optuna's folder store, except that an artifact appears only whole: it is written to ``.partial-<id>-<random>``
    in the same folder and renamed to its id when complete, so a full disk or a killed process leaves no truncated
    artifact under a real id (``gcrl-hpo gc`` removes the ``.partial-`` files)."""

    def write(self, artifact_id: str, content_body: BinaryIO) -> None:
        final = self._get_filepath(artifact_id)
        partial = final.with_name(f"{PARTIAL_PREFIX}{final.name}-{os.urandom(4).hex()}")
        try:
            with open(partial, "wb") as handle:
                shutil.copyfileobj(content_body, handle)
            os.replace(partial, final)
        except BaseException:
            with contextlib.suppress(OSError):
                partial.unlink()
            raise


class ArtifactError(StorageError):
    """An artifact is missing, unreadable or fails its sha256 check; the message names it and what to do."""


def sha256_hex(data: bytes) -> str:
    """The sha256 hex digest recorded next to every artifact id."""
    return hashlib.sha256(data).hexdigest()


class PrefixedArtifactStore:
    """An artifact store that keeps every artifact under ``prefix/`` of another store (``s3://bucket/prefix``)."""

    def __init__(self, store: ArtifactStore, prefix: str) -> None:
        self.store = store
        self.prefix = prefix.strip("/")

    def _key(self, artifact_id: str) -> str:
        return f"{self.prefix}/{artifact_id}" if self.prefix else artifact_id

    def open_reader(self, artifact_id: str) -> BinaryIO:
        return self.store.open_reader(self._key(artifact_id))

    def write(self, artifact_id: str, content_body: BinaryIO) -> None:
        self.store.write(self._key(artifact_id), content_body)

    def remove(self, artifact_id: str) -> None:
        self.store.remove(self._key(artifact_id))


def open_artifact_store(uri: str | None = None) -> ArtifactStore:
    """The artifact store at ``uri`` (resolved by :func:`~gcrl_hpo.storage.urls.resolve_artifact_uri`).

    A folder becomes an :class:`AtomicFileSystemArtifactStore` (Optuna's folder store, writing through a temporary
    name; the folder is created); ``s3://bucket`` a
    :class:`~optuna.artifacts.Boto3ArtifactStore`, with ``s3://bucket/prefix`` keeping the objects under ``prefix/``.
    Raises :class:`ArtifactError` when the folder cannot be created or boto3 is missing.
    """
    resolved = resolve_artifact_uri(uri)
    if resolved.startswith("s3://"):
        parts = urlsplit(resolved)
        try:
            import boto3  # noqa: F401
        except ImportError:
            raise ArtifactError(
                f"artifact store {resolved} needs boto3, which is not installed: pip install 'gcrl-hpo[s3]' "
                "(or pass a shared folder as --artifacts)"
            ) from None
        store: Any = Boto3ArtifactStore(parts.netloc)
        if parts.path.strip("/"):
            store = PrefixedArtifactStore(store, parts.path)
        return store
    path = Path(resolved)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ArtifactError(
            f"cannot create the artifact folder {path}: {err}. Fix: pass a writable folder (or s3://bucket/prefix) "
            "as --artifacts or set GCRL_HPO_ARTIFACTS"
        ) from None
    if not os.access(path, os.W_OK):
        raise ArtifactError(f"the artifact folder {path} is not writable. Fix: pass a writable folder as --artifacts")
    return AtomicFileSystemArtifactStore(path)


def check_artifact_uri(uri: str | None = None) -> str:
    """Check, creating nothing, that the artifact store at ``uri`` could be opened and written; return the resolved
    URI. A folder must be a writable folder, or not exist yet below a writable one; ``s3://`` needs boto3. Raises
    :class:`ArtifactError` naming the problem and the fix (so a command can refuse before it creates its storage)."""
    resolved = resolve_artifact_uri(uri)
    if resolved.startswith("s3://"):
        if importlib.util.find_spec("boto3") is None:
            raise ArtifactError(
                f"artifact store {resolved} needs boto3, which is not installed: pip install 'gcrl-hpo[s3]' "
                "(or pass a shared folder as --artifacts)"
            )
        return resolved
    path = Path(resolved).expanduser().absolute()
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    fix = "Fix: pass a writable folder (or s3://bucket/prefix) as --artifacts or set GCRL_HPO_ARTIFACTS"
    if not existing.is_dir():
        raise ArtifactError(f"the artifact folder {path} cannot be created: {existing} is not a folder. {fix}")
    if not os.access(existing, os.W_OK | os.X_OK):
        what = "is not writable" if existing == path else f"cannot be created: {existing} is not writable"
        raise ArtifactError(f"the artifact folder {path} {what}. {fix}")
    return resolved


def upload_bytes(
    study_or_trial: optuna.Study | optuna.Trial | FrozenTrial,
    store: ArtifactStore,
    data: bytes,
    filename: str,
    storage: BaseStorage | None = None,
) -> tuple[str, str]:
    """Store ``data`` as an artifact of the study or (unfinished) trial; return ``(artifact_id, sha256)``.

    ``filename`` is the name the artifact is listed under (its extension sets the MIME type); ``storage`` is required
    for a :class:`~optuna.trial.FrozenTrial`. The caller records ``{artifact_id, sha256}`` where the schema says
    (e.g. the trial's ``checkpoints`` attribute), so a download can be verified. Raises :class:`ArtifactError` when
    the store cannot take the bytes (an unwritable folder, a missing bucket, refused credentials, no endpoint).
    """
    if not filename or os.sep in filename or (os.altsep and os.altsep in filename):
        raise ValueError(f"filename={filename!r}: must be a plain file name (no folders)")
    digest = sha256_hex(data)
    folder = tempfile.mkdtemp(prefix="gcrl-hpo-upload-")
    try:
        file_path = os.path.join(folder, filename)
        with open(file_path, "wb") as handle:
            handle.write(data)
        with _store_errors(filename, store):
            artifact_id = upload_artifact(
                artifact_store=store, file_path=file_path, study_or_trial=study_or_trial, storage=storage
            )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return artifact_id, digest


def put_bytes(store: ArtifactStore, artifact_id: str, data: bytes) -> str:
    """Write ``data`` under ``artifact_id`` with no Optuna record (the caller records the id and the returned sha256,
    e.g. a snapshot's ``snapshot`` attribute); :class:`ArtifactError` as :func:`upload_bytes`."""
    with _store_errors(artifact_id, store):
        store.write(artifact_id, io.BytesIO(data))
    return sha256_hex(data)


@contextlib.contextmanager
def _store_errors(what: str, store: ArtifactStore) -> Iterator[None]:
    """The artifact store's own errors (not the RDB's) as one :class:`ArtifactError` naming ``what`` and the fix."""
    try:
        yield
    except Exception as err:
        if not _is_store_error(err):
            raise  # e.g. the RDB's own errors, reported by the storage layer
        reason = " ".join(str(err).split()) or type(err).__name__
        raise ArtifactError(
            f"{what} cannot be written to the artifact store {_describe(store)}: {reason}. Fix: check that "
            "the folder is writable, or that the bucket exists and the credentials may write to it"
        ) from None


def download_bytes(store: ArtifactStore, artifact_id: str, expected_sha256: str) -> bytes:
    """The bytes of artifact ``artifact_id``, verified against ``expected_sha256``.

    Raises :class:`ArtifactError` naming the artifact when it is missing, unreadable or its digest differs (a corrupt,
    truncated or replaced file).
    """
    folder = tempfile.mkdtemp(prefix="gcrl-hpo-download-")
    try:
        file_path = os.path.join(folder, "artifact")
        try:
            download_artifact(artifact_store=store, file_path=file_path, artifact_id=artifact_id)
        except ArtifactNotFound as err:
            if _s3_error_code(err.__cause__) == "NoSuchBucket":  # Optuna reports any S3 404 as ArtifactNotFound
                raise ArtifactError(
                    f"artifact {artifact_id} cannot be read from {_describe(store)}: the bucket does not exist "
                    "there. Fix: pass the --artifacts store the landscape was trained with and point boto3 at its "
                    "endpoint (AWS_ENDPOINT_URL or the profile's endpoint_url)"
                ) from None
            raise ArtifactError(
                f"artifact {artifact_id} is not in the artifact store {_describe(store)}. Fix: pass the "
                "--artifacts store the landscape was trained with (or set GCRL_HPO_ARTIFACTS); if it was deleted, "
                "the trial that made it must be trained again"
            ) from None
        except Exception as err:  # noqa: BLE001 - OSError, botocore's ClientError, …: all mean "cannot read"
            reason = " ".join(str(err).split()) or type(err).__name__
            raise ArtifactError(f"artifact {artifact_id} cannot be read from {_describe(store)}: {reason}") from None
        with open(file_path, "rb") as handle:
            data = handle.read()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    digest = sha256_hex(data)
    if digest != expected_sha256:
        raise ArtifactError(
            f"artifact {artifact_id} in {_describe(store)} failed its sha256 check (expected {expected_sha256}, got "
            f"{digest}): the file is corrupt or was replaced. Fix: restore it from a backup or train its trial again"
        )
    return data


def _describe(store: Any) -> str:
    """Where ``store`` is, for messages: a folder, or ``s3://bucket[/prefix] at <endpoint>``."""
    if isinstance(store, FileSystemArtifactStore):
        return str(getattr(store, "_base_path", "the filesystem artifact store"))
    if isinstance(store, PrefixedArtifactStore):
        if isinstance(store.store, Boto3ArtifactStore):
            return f"s3://{store.store.bucket}/{store.prefix}{_endpoint(store.store)}"
        return f"{_describe(store.store)}/{store.prefix}"
    if isinstance(store, Boto3ArtifactStore):
        return f"s3://{store.bucket}{_endpoint(store)}"
    return type(store).__name__


def _endpoint(store: Boto3ArtifactStore) -> str:
    """`` at <endpoint URL>`` of the store's boto3 client (which server was asked), or nothing if unknown."""
    url = getattr(getattr(getattr(store, "client", None), "meta", None), "endpoint_url", None)
    return f" at {url}" if url else ""


def _s3_error_code(err: BaseException | None) -> str | None:
    """The S3 error code (``NoSuchKey``, ``NoSuchBucket``, …) of a botocore ``ClientError``, else ``None``."""
    response = getattr(err, "response", None)
    return response.get("Error", {}).get("Code") if isinstance(response, dict) else None


def _is_store_error(err: BaseException) -> bool:
    """Whether ``err`` came from the artifact store itself: a filesystem error, or boto3's / botocore's."""
    return isinstance(err, OSError) or type(err).__module__.split(".")[0] in ("boto3", "botocore")
