"""Where the dataset files live: the ``dataset_dir`` argument (CLI ``--dataset-dir``), else the environment variable
``GCRL_HPO_DATASET_DIR``, else OGBench's default ``~/.ogbench/data``.

It imports neither numpy nor OGBench at start-up, so the CLI can name the variable in its options and start fast.
"""

from __future__ import annotations

import os
from pathlib import Path

DATASET_DIR_ENV = "GCRL_HPO_DATASET_DIR"


def default_dataset_dir() -> Path:
    """``$GCRL_HPO_DATASET_DIR`` if set, else OGBench's default dataset directory (``~/.ogbench/data``)."""
    from ogbench.utils import DEFAULT_DATASET_DIR

    return Path(os.environ.get(DATASET_DIR_ENV) or DEFAULT_DATASET_DIR).expanduser()


def resolve_dataset_dir(dataset_dir: str | os.PathLike | None) -> Path:
    """``dataset_dir`` (user home expanded) when given, else :func:`default_dataset_dir`."""
    return Path(dataset_dir).expanduser() if dataset_dir is not None else default_dataset_dir()
