"""Names in the storage: the phase studies ``<landscape>/phase-<i>``, the file names artifacts are uploaded under,
and the worker id a trial records."""

from __future__ import annotations

import os
import re
import socket
from typing import Any

from gcrl_hpo.storage.schema.errors import SchemaError

__all__ = [
    "checkpoint_filename",
    "diagnostics_filename",
    "is_landscape_name",
    "parse_study_name",
    "snapshot_filename",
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


def snapshot_filename(landscape: str, phase: int, config_index: int, step: int) -> str:
    """The file name a trial's training snapshot at phase step ``step`` is uploaded under."""
    return f"{landscape}_phase-{phase}_config-{config_index}_snapshot-step-{step}.safetensors"


def worker_id() -> str:
    """This process as the trial attribute ``worker``: ``<host>:<pid>``."""
    return f"{socket.gethostname()}:{os.getpid()}"
