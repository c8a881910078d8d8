"""Names in the storage: the phase studies ``<landscape>/phase-<i>``, the file names artifacts are uploaded under,
the snapshots' artifact ids, and the worker id a trial records."""

from __future__ import annotations

import os
import re
import socket
import uuid
from typing import Any

from gcrl_hpo.storage.schema.errors import SchemaError

__all__ = [
    "checkpoint_filename",
    "curves_filename",
    "diagnostics_filename",
    "is_landscape_name",
    "parse_study_name",
    "parse_snapshot_artifact_id",
    "snapshot_artifact_id",
    "study_name",
    "worker_id",
]

_LANDSCAPE_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
_STUDY_NAME = re.compile(rf"^(?P<landscape>{_LANDSCAPE_NAME})/phase-(?P<phase>[1-9][0-9]*)$")


def is_landscape_name(value: Any) -> bool:
    """Whether ``value`` is a landscape name: a string of letters, digits, '-', '_' and '.', starting with a letter or
    digit."""
    return isinstance(value, str) and re.fullmatch(_LANDSCAPE_NAME, value) is not None


def study_name(landscape: str, phase: int) -> str:
    """The study of phase ``phase`` (1-based) of ``landscape``: ``<landscape>/phase-<i>``."""
    if not is_landscape_name(landscape):
        raise SchemaError(
            f"landscape name {landscape!r}: must be letters, digits, '-', '_' and '.', starting with a letter or digit"
        )
    if not isinstance(phase, int) or isinstance(phase, bool) or phase < 1:
        raise SchemaError(f"phase {phase!r}: must be an integer ≥ 1 (phases are 1-based)")
    return f"{landscape}/phase-{phase}"


def parse_study_name(name: str) -> tuple[str, int] | None:
    """``(landscape, phase)`` for a phase study name ``<landscape>/phase-<i>``; ``None`` for any other study."""
    match = _STUDY_NAME.match(name)
    if match is None:
        return None
    return match.group("landscape"), int(match.group("phase"))


def checkpoint_filename(landscape: str, phase: int, config_index: int, seed: int) -> str:
    """The file name a member checkpoint artifact is uploaded under (what the dashboard lists)."""
    return f"{landscape}_phase-{phase}_config-{config_index}_seed-{seed}.safetensors"


def diagnostics_filename(landscape: str, phase: int, config_index: int) -> str:
    """The file name a trial's raw diagnostic arrays are uploaded under (one ``.npz`` per trial, all its seeds)."""
    return f"{landscape}_phase-{phase}_config-{config_index}_diagnostics.npz"


def curves_filename(landscape: str, phase: int, config_index: int) -> str:
    """The file name a trial's learning curves are uploaded under (one JSON per trial, all its seeds)."""
    return f"{landscape}_phase-{phase}_config-{config_index}_curves.json"


def snapshot_artifact_id(landscape: str, phase: int, config_index: int, step: int) -> str:
    """A new artifact id for a trial's training snapshot at phase step ``step``:
    ``snapshot_<landscape>_phase-<i>_config-<k>_step-<t>_<uuid4 hex>``. Snapshots are written under their own ids,
    with no Optuna artifact record (they are removed once superseded: a record would outlive its file in the
    dashboard); the id says whose snapshot it is (:func:`parse_snapshot_artifact_id`)."""
    return f"snapshot_{landscape}_phase-{phase}_config-{config_index}_step-{step}_{uuid.uuid4().hex}"


_SNAPSHOT_ID = re.compile(r"^snapshot_(?P<landscape>.+)_phase-(\d+)_config-(\d+)_step-(\d+)_[0-9a-f]{32}$")


def parse_snapshot_artifact_id(artifact_id: str) -> tuple[str, int, int, int] | None:
    """``(landscape, phase, config_index, step)`` of a snapshot's artifact id; ``None`` for any other id."""
    found = _SNAPSHOT_ID.match(artifact_id)
    if found is None:
        return None
    return found["landscape"], int(found[2]), int(found[3]), int(found[4])


def worker_id() -> str:
    """This process as the trial attribute ``worker``: ``<host>:<pid>``."""
    return f"{socket.gethostname()}:{os.getpid()}"
