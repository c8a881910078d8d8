"""The per-trial diagnostics artifact: how :mod:`gcrl_hpo.training.diagnostics` writes its raw arrays and how the
analysis
reads them back (NumPy only: reading an artifact never imports PyTorch).

A trial's artifact is one compressed ``.npz`` of plain arrays (no pickles), format :data:`ARTIFACT_FORMAT`, uploaded
to the trial as :func:`~gcrl_hpo.storage.schema.diagnostics_filename` (``storage/SCHEMA.md``, trial attribute
``diagnostics_artifact``). Its keys are those of :meth:`gcrl_hpo.training.diagnostics.MemberDiagnostics.arrays` plus
what
the worker adds (``train_advantage``):

* :func:`diagnostics_npz_bytes` / :func:`read_diagnostics_npz` — every array, as written (the worker's and
  ``gcrl-hpo diagnose``'s writer, and a faithful reader for tests and tools);
* :class:`RawArrays` with :func:`encode_raw_arrays` / :func:`decode_raw_arrays` — the part the analysis tables use
  (the matched-goal advantages A⁺ per seed and the oracle advantage), with unevaluated seeds dropped;
* :func:`json_diagnostics` — the per-seed scalars as the trial attribute ``diagnostics`` stores them (NaN → null).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gcrl_hpo.errors import GcrlHpoError

__all__ = [
    "ARTIFACT_FORMAT",
    "RawArrays",
    "RawArraysError",
    "decode_raw_arrays",
    "diagnostics_npz_bytes",
    "encode_raw_arrays",
    "json_diagnostics",
    "read_diagnostics_npz",
]

#: Version tag stored in every raw-array artifact (key ``format``).
ARTIFACT_FORMAT = "gcrl_hpo.diagnostics/1"


class RawArraysError(GcrlHpoError):
    """A raw-array artifact is unreadable or not in the expected layout."""


def json_diagnostics(values: Mapping[str, Sequence[float]]) -> dict[str, list[float | None]]:
    """``{name: [value per seed]}`` with non-finite values as ``None`` (JSON ``null``; the schema reads it as NaN)."""
    return {name: [float(v) if math.isfinite(float(v)) else None for v in seq] for name, seq in values.items()}


def diagnostics_npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """The raw-array artifact: a compressed ``.npz`` (no pickled objects) of
    :meth:`~gcrl_hpo.training.diagnostics.MemberDiagnostics.arrays`."""
    for name, array in arrays.items():
        if np.asarray(array).dtype == object:
            raise ValueError(f"array {name!r} has dtype object: the artifact holds plain arrays only")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **{name: np.asarray(array) for name, array in arrays.items()})
    return buffer.getvalue()


def read_diagnostics_npz(data: bytes) -> dict[str, np.ndarray]:
    """Read a raw-array artifact back (``allow_pickle=False``); ``0-d`` entries stay 0-d arrays."""
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    if str(arrays.get("format", "")) != ARTIFACT_FORMAT:
        raise ValueError(f"not a diagnostics artifact of format {ARTIFACT_FORMAT!r} (format {arrays.get('format')!r})")
    return arrays


@dataclass(frozen=True)
class RawArrays:
    """The part of a trial's raw diagnostic arrays the analysis tables read.

    Attributes:
        seeds: the seeds, in row order.
        adv_matched: ``[K, n]`` matched-goal advantages A⁺ per seed, on the same n transitions for every seed (the
            diagonals of the M cross-goal matrices of the fixed validation batches, concatenated; n = B·M).
        oracle_adv: ``[n]`` the oracle (Euclidean progress) advantage of the same transitions, or ``None``.
    """

    seeds: tuple[int, ...]
    adv_matched: np.ndarray
    oracle_adv: np.ndarray | None = None


def encode_raw_arrays(raw: RawArrays) -> bytes:
    """:class:`RawArrays` as ``.npz`` bytes in the artifact's layout: ``format``, ``seeds``, ``adv_matched [K, n]``,
    ``evaluated [K]`` and, when there is one, ``oracle_advantage [n]``."""
    arrays: dict[str, np.ndarray] = {
        "format": np.array(ARTIFACT_FORMAT),
        "seeds": np.asarray(raw.seeds, dtype=np.int64),
        "adv_matched": np.asarray(raw.adv_matched, dtype=np.float32),
        "evaluated": np.ones(len(raw.seeds), dtype=bool),
    }
    if raw.oracle_adv is not None:
        arrays["oracle_advantage"] = np.asarray(raw.oracle_adv, dtype=np.float32)
    return diagnostics_npz_bytes(arrays)


def decode_raw_arrays(data: bytes, where: str = "raw arrays") -> RawArrays:
    """Read a per-trial diagnostics artifact (``.npz``, no pickles) into :class:`RawArrays`.

    Reads ``adv_matched`` (``[K, n]``, or ``[K, M, B]`` flattened per seed), ``seeds`` (default 0..K−1) and the
    oracle ``oracle_advantage`` (or ``oracle_adv``); seeds that were not evaluated (``evaluated`` False, or a row with
    a non-finite advantage: a diverged member) are dropped. A ``format`` other than :data:`ARTIFACT_FORMAT` is
    refused (an artifact without one is read as this format). Raises :class:`RawArraysError` naming ``where``.
    """
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            files = set(npz.files)
            fmt = str(npz["format"]) if "format" in files else ARTIFACT_FORMAT
            adv = np.asarray(npz["adv_matched"], dtype=float)
            seeds = [int(s) for s in npz["seeds"]] if "seeds" in files else list(range(adv.shape[0]))
            evaluated = np.asarray(npz["evaluated"], dtype=bool) if "evaluated" in files else None
            key = "oracle_advantage" if "oracle_advantage" in files else "oracle_adv"
            oracle = np.asarray(npz[key], dtype=float).reshape(-1) if key in files else None
    except (OSError, KeyError, ValueError, EOFError) as err:
        raise RawArraysError(f"{where}: not a raw-array .npz with 'adv_matched' ({err})") from None
    if fmt != ARTIFACT_FORMAT:
        raise RawArraysError(f"{where}: artifact format {fmt!r}, this analysis reads {ARTIFACT_FORMAT!r}")
    if adv.ndim < 2 or adv.shape[0] != len(seeds):
        raise RawArraysError(f"{where}: adv_matched must be [K = {len(seeds)}, n] (or [K, M, B]), got {adv.shape}")
    adv = adv.reshape(adv.shape[0], -1)
    keep = np.all(np.isfinite(adv), axis=1)
    if evaluated is not None and evaluated.shape == keep.shape:
        keep &= evaluated
    if oracle is not None and (oracle.size != adv.shape[1] or not np.all(np.isfinite(oracle))):
        raise RawArraysError(f"{where}: oracle advantage has {oracle.size} values for {adv.shape[1]} transitions")
    return RawArrays(
        seeds=tuple(s for s, k in zip(seeds, keep, strict=True) if k), adv_matched=adv[keep], oracle_adv=oracle
    )
