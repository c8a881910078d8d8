"""Artifacts that nothing references, found (and on request removed) without ever touching a referenced one.

An artifact is *referenced* when its id appears under an ``artifact_id`` key anywhere in the user attributes of any
study or trial of the storage (checkpoints, snapshots, diagnostics, lineages, start points, recomputed diagnostics:
``storage/SCHEMA.md``), or when Optuna's artifact record (``artifacts:<id>``) of it is on a *study* (the report
figures). What is left in the store falls in three kinds:

* ``unreferenced`` — recorded by Optuna on a trial of the landscape, or a snapshot of the landscape (snapshots have
  no Optuna record; their ids name their landscape, ``schema.snapshot_artifact_id``), but referenced by no
  attribute: a snapshot superseded by a newer one whose worker was killed before it removed the old one, or an upload
  whose record could not be written (a database outage, a full disk).
* ``unrecorded`` — an object that no study or trial of this storage records at all: the upload succeeded but Optuna's
  record of it failed. It cannot be traced to a landscape; if another storage shares this artifact store, these may
  be its artifacts.
* ``partial`` — a temporary file of an interrupted write (``.partial-*``; writes go to a temporary name and are
  renamed when complete).

Only objects older than ``min_age`` seconds are candidates: an upload is written first and recorded a moment later,
and a collection must never race a live worker.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from optuna.artifacts import get_all_artifact_meta
from optuna.storages import BaseStorage

from gcrl_hpo.storage.artifacts import PARTIAL_PREFIX, ArtifactError
from gcrl_hpo.storage.schema.names import parse_snapshot_artifact_id, parse_study_name, study_name
from gcrl_hpo.storage.urls import resolve_artifact_uri

__all__ = [
    "DEFAULT_MIN_AGE",
    "Orphan",
    "StoredObject",
    "attribute_artifact_ids",
    "find_orphans",
    "list_stored_objects",
    "remove_orphans",
]

DEFAULT_MIN_AGE = 3600.0
"""Seconds an object must have existed before it can be collected."""


@dataclass(frozen=True)
class StoredObject:
    """One object in the artifact store: its id (the key under the store's prefix), size and last modification."""

    artifact_id: str
    size: int
    modified: float


@dataclass(frozen=True)
class Orphan:
    """An object nothing references: its ``kind`` (see the module docstring) and, for ``unreferenced``, the trial
    that records it and the file name it was uploaded as."""

    kind: str
    artifact_id: str
    size: int
    age_seconds: float
    where: str = ""


def list_stored_objects(uri: str | None = None) -> list[StoredObject]:
    """Every object of the artifact store at ``uri`` (a folder, or ``s3://bucket[/prefix]``)."""
    resolved = resolve_artifact_uri(uri)
    if resolved.startswith("s3://"):
        return list(_s3_objects(resolved))
    folder = Path(resolved)
    if not folder.is_dir():
        raise ArtifactError(f"the artifact folder {folder} does not exist. Fix: pass the landscape's --artifacts")
    out = []
    for entry in os.scandir(folder):
        if entry.is_file(follow_symlinks=False):
            stat = entry.stat(follow_symlinks=False)
            out.append(StoredObject(entry.name, stat.st_size, stat.st_mtime))
    return out


def _s3_objects(uri: str) -> Iterator[StoredObject]:
    import boto3

    parts = urlsplit(uri)
    prefix = parts.path.strip("/")
    prefix = f"{prefix}/" if prefix else ""
    pages = boto3.client("s3").get_paginator("list_objects_v2").paginate(Bucket=parts.netloc, Prefix=prefix)
    for page in pages:
        for item in page.get("Contents", []):
            key = item["Key"][len(prefix) :]
            if key and "/" not in key:
                yield StoredObject(key, int(item["Size"]), item["LastModified"].timestamp())


def attribute_artifact_ids(value: Any, out: set[str]) -> None:
    """Every string under an ``artifact_id`` key, at any depth of ``value`` (a JSON attribute value)."""
    if isinstance(value, dict):
        for key, item in value.items():
            if key == "artifact_id" and isinstance(item, str):
                out.add(item)
            else:
                attribute_artifact_ids(item, out)
    elif isinstance(value, (list, tuple)):
        for item in value:
            attribute_artifact_ids(item, out)


def _references(storage: BaseStorage, landscape: str) -> tuple[set[str], set[str], dict[str, str]]:
    """``(referenced, recorded, unreferenced_where)``: the ids referenced (see the module docstring), the ids Optuna
    records anywhere, and for each id recorded on a trial of ``landscape``, where (study, trial, file name)."""
    referenced: set[str] = set()
    recorded: set[str] = set()
    trial_uploads: dict[str, str] = {}
    for frozen in storage.get_all_studies():
        study_id = storage.get_study_id_from_name(frozen.study_name)
        attribute_artifact_ids(storage.get_study_user_attrs(study_id), referenced)
        for key in storage.get_study_system_attrs(study_id):
            if key.startswith("artifacts:"):
                artifact_id = key.removeprefix("artifacts:")
                recorded.add(artifact_id)
                referenced.add(artifact_id)  # a study's artifacts (figures) are referenced by their record
        parsed = parse_study_name(frozen.study_name)
        ours = parsed is not None and parsed[0] == landscape
        for trial in storage.get_all_trials(study_id, deepcopy=False):
            attribute_artifact_ids(trial.user_attrs, referenced)
            for meta in get_all_artifact_meta(trial, storage=storage):
                recorded.add(meta.artifact_id)
                if ours:
                    trial_uploads[meta.artifact_id] = f"{frozen.study_name} trial {trial.number}: {meta.filename}"
    return referenced, recorded, trial_uploads


def find_orphans(
    storage: BaseStorage, landscape: str, artifact_uri: str | None = None, min_age: float = DEFAULT_MIN_AGE
) -> list[Orphan]:
    """The objects of the artifact store that nothing references, by kind then id (see the module docstring)."""
    objects = list_stored_objects(artifact_uri)
    referenced, recorded, trial_uploads = _references(storage, landscape)
    now = time.time()
    orphans = []
    for item in objects:
        age = now - item.modified
        if age < min_age:
            continue
        if item.artifact_id.startswith(PARTIAL_PREFIX):
            orphans.append(Orphan("partial", item.artifact_id, item.size, age))
        elif item.artifact_id in referenced:
            continue
        elif (snapshot := parse_snapshot_artifact_id(item.artifact_id)) is not None:
            name, phase, config_index, step = snapshot
            if name == landscape:  # another landscape's snapshots are its own collection's
                where = f"{study_name(name, phase)} config {config_index}: snapshot at step {step}"
                orphans.append(Orphan("unreferenced", item.artifact_id, item.size, age, where))
        elif item.artifact_id in trial_uploads:
            orphans.append(Orphan("unreferenced", item.artifact_id, item.size, age, trial_uploads[item.artifact_id]))
        elif item.artifact_id not in recorded:
            orphans.append(Orphan("unrecorded", item.artifact_id, item.size, age))
    return sorted(orphans, key=lambda o: (o.kind, o.artifact_id))


def remove_orphans(store: Any, orphans: list[Orphan]) -> int:
    """Remove every orphan from ``store`` (an open artifact store); returns the bytes freed. Already-gone objects are
    skipped."""
    freed = 0
    for orphan in orphans:
        try:
            store.remove(orphan.artifact_id)
        except FileNotFoundError:
            continue
        except Exception as err:  # noqa: BLE001 - Optuna's ArtifactNotFound, or boto3's NoSuchKey
            if "not found" in str(err).lower() or "nosuchkey" in str(err).lower():
                continue
            raise
        freed += orphan.size
    return freed
