"""Writing OGBench-format ``.npz`` files so that nothing half-written ever sits under a final name."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gcrl_hpo.data.errors import DatasetExistsError
from gcrl_hpo.storage.files import write_atomic


def dataset_paths(dataset_dir: str | os.PathLike, name: str) -> tuple[Path, Path]:
    """``(<dir>/<name>.npz, <dir>/<name>-val.npz)``, the two files OGBench's loader reads."""
    directory = Path(dataset_dir).expanduser()
    return directory / f"{name}.npz", directory / f"{name}-val.npz"


def refuse_overwrite(paths: tuple[Path, ...], force: bool) -> None:
    """Raise :class:`DatasetExistsError` if any path exists and ``force`` is not set."""
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise DatasetExistsError(
            f"dataset file(s) already exist: {', '.join(existing)}. Nothing was written; pass --force to replace them."
        )


def write_npz_atomic(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` compressed to ``path`` through a temporary file in the same folder and an atomic rename."""
    write_atomic(path, lambda handle: np.savez_compressed(handle, **arrays))


def write_dataset_pair(
    dataset_dir: str | os.PathLike,
    name: str,
    train: Mapping[str, np.ndarray],
    val: Mapping[str, np.ndarray],
    force: bool = False,
) -> tuple[Path, Path]:
    """Write ``<name>.npz`` and ``<name>-val.npz``; refuse to replace existing files unless ``force``.

    Returns the two paths. The validation file is written first and the training file last, so a dataset whose
    training file exists always has its validation file too.
    """
    train_path, val_path = dataset_paths(dataset_dir, name)
    refuse_overwrite((train_path, val_path), force)
    write_npz_atomic(val_path, val)
    write_npz_atomic(train_path, train)
    return train_path, val_path
