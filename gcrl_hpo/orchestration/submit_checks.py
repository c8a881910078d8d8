"""The checks ``gcrl-hpo submit`` makes on the submitting machine before anything is submitted, and the error they
raise (:class:`SubmitError`): the storage and artifact URLs, the artifact store (written to and read back), the
workers' device name.

The submission itself: :mod:`gcrl_hpo.orchestration.slurm`.
"""

from __future__ import annotations

import io
import os
import uuid
from typing import Any

from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.urls import (
    ARTIFACTS_ENV,
    STORAGE_ENV,
    mask_password,
    resolve_artifact_uri,
    resolve_storage_url,
    storage_kind,
)

__all__ = [
    "SubmitError",
    "check_artifact_store",
    "check_device_name",
    "check_submit_urls",
]

_DEVICE_KINDS = ("cpu", "cuda", "mps", "xpu")


class SubmitError(GcrlHpoError):
    """A submission that cannot work as asked; the message names the setting and the fix. Nothing was submitted."""


def check_submit_urls(storage_url: str | None, artifact_uri: str | None, executor: str) -> tuple[str, str]:
    """The storage URL and artifact URI every job will use, resolved; both are required (given or from
    ``GCRL_HPO_STORAGE`` / ``GCRL_HPO_ARTIFACTS``), and a SQLite storage only for the local executor."""
    storage_url = storage_url or os.environ.get(STORAGE_ENV) or None
    if storage_url is None:
        raise SubmitError(
            "submit needs a storage every job can reach: pass --storage postgresql://user:password@host:5432/database "
            f"(or set {STORAGE_ENV}); the default SQLite file gcrl-hpo-data/gcrl_hpo.db lives on this machine only"
        )
    url = resolve_storage_url(storage_url)
    if storage_kind(url) == "sqlite" and executor != "local":
        raise SubmitError(
            f"the storage {mask_password(url)} is a SQLite file, which SLURM jobs cannot share: it lives on this "
            "machine's disk (other nodes cannot open it, and SQLite's locking is unsafe over network filesystems). "
            "Fix: pass --storage postgresql://user:password@host:5432/database (a server the compute nodes reach), "
            "or --executor local to run the jobs on this machine"
        )
    artifact_uri = artifact_uri or os.environ.get(ARTIFACTS_ENV) or None
    if artifact_uri is None:
        raise SubmitError(
            "submit needs an artifact store every job can reach: pass --artifacts with a folder on a filesystem the "
            f"compute nodes share, or s3://bucket/prefix (or set {ARTIFACTS_ENV})"
        )
    return url, resolve_artifact_uri(artifact_uri)


def check_artifact_store(uri: str) -> Any:
    """Open the artifact store and write, read back and remove a probe object: a store the jobs could not use fails
    here, before anything is submitted."""
    from gcrl_hpo.storage.artifacts import ArtifactError

    store = open_artifact_store(uri)
    probe = f"gcrl-hpo-submit-probe-{uuid.uuid4().hex}"
    body = b"gcrl-hpo submit: the artifact store is reachable"
    try:
        store.write(probe, io.BytesIO(body))
        try:
            with store.open_reader(probe) as reader:
                if reader.read() != body:
                    raise OSError("the object read back differs from the one written")
        finally:
            store.remove(probe)
    except Exception as err:  # noqa: BLE001 - OSError, botocore's errors, …: all mean the jobs cannot use it
        reason = " ".join(str(err).split()) or type(err).__name__
        raise ArtifactError(
            f"the artifact store {uri} cannot be used: writing a probe object failed ({reason}). Fix: pass a writable "
            "folder on a shared filesystem or a reachable s3://bucket/prefix as --artifacts"
        ) from None
    return store


def check_device_name(device: str, gpus: int, executor: str) -> None:
    kind, _, index = device.partition(":")
    if kind not in _DEVICE_KINDS or (index and not index.isdigit()):
        raise SubmitError(f"device {device!r} is not a torch device gcrl-hpo knows: use cpu, cuda, cuda:<i>, mps, xpu")
    if kind == "cuda" and gpus < 1:
        raise SubmitError(
            f"the workers train on {device!r} but get no GPU: pass --gpus-per-worker 1 (or more), or --device cpu"
        )
    if kind == "cuda" and index and int(index) >= gpus:
        raise SubmitError(f"device {device!r} needs at least {int(index) + 1} GPUs per worker (--gpus-per-worker)")
    if executor == "slurm" and kind in ("mps", "xpu"):
        raise SubmitError(f"device {device!r}: SLURM jobs here ask for CUDA GPUs (--gpus-per-node); use cuda or cpu")
