"""Dataset fingerprints: a sha256 over a dataset file's arrays, so every worker of a landscape trains on the same data.

The fingerprint of one ``.npz`` file is the sha256 of, for each array in the file in sorted key order: the key, the
dtype (``numpy.dtype.str``, e.g. ``<f4``), the shape, then the array's C-order bytes, each field ending in a NUL byte
(algorithm ``"sha256-arrays-v1"``, documented in ``storage/SCHEMA.md``). It depends on the arrays only, not on the
zip container (compression, timestamps, member order), so an identical dataset written twice or copied elsewhere has
the same fingerprint, and a dataset generated with another seed or episode count does not.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from gcrl_hpo.data.errors import DatasetValidationError

__all__ = ["FINGERPRINT_ALGORITHM", "array_fingerprint", "dataset_fingerprint", "file_fingerprint"]

#: The name stored beside every fingerprint; a reader that does not know it cannot compare.
FINGERPRINT_ALGORITHM = "sha256-arrays-v1"

_CACHE: dict[tuple[str, int, int], str] = {}


def array_fingerprint(arrays: dict[str, np.ndarray]) -> str:
    """The sha256 hex digest of ``arrays`` as described in the module docstring."""
    digest = hashlib.sha256()
    for key in sorted(arrays):
        array = np.ascontiguousarray(arrays[key])
        for field in (key, array.dtype.str, ",".join(str(n) for n in array.shape)):
            digest.update(field.encode("utf-8") + b"\0")
        digest.update(memoryview(array).cast("B") if array.size else b"")
        digest.update(b"\0")
    return digest.hexdigest()


def file_fingerprint(path: str | os.PathLike) -> str:
    """The fingerprint of one ``.npz`` dataset file (cached per path, size and modification time in this process)."""
    path = Path(path).expanduser().absolute()
    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _CACHE:
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {name: npz[name] for name in npz.files}
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
            raise DatasetValidationError(
                str(path), None, f"cannot read its arrays to fingerprint them ({err})"
            ) from err
        _CACHE[key] = array_fingerprint(arrays)
    return _CACHE[key]


def dataset_fingerprint(train_path: str | os.PathLike, val_path: str | os.PathLike) -> dict[str, Any]:
    """``{"algorithm", "train": {"file", "sha256"}, "val": {"file", "sha256"}}`` of a dataset's two split files."""
    return {
        "algorithm": FINGERPRINT_ALGORITHM,
        "train": {"file": Path(train_path).name, "sha256": file_fingerprint(train_path)},
        "val": {"file": Path(val_path).name, "sha256": file_fingerprint(val_path)},
    }
