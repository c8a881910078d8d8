"""A trial's raw diagnostic arrays found in the storage and the artifact store, and decoded.

Beside :mod:`gcrl_hpo.analysis.loading`, the other module of the analysis that reads the storage.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import pandas as pd
from optuna.storages import BaseStorage

from gcrl_hpo.analysis.loading import LandscapeData
from gcrl_hpo.storage.raw_arrays import RawArrays, RawArraysError, decode_raw_arrays
from gcrl_hpo.storage.schema import TrialAttr, diagnostics_filename

__all__ = ["RawArraySource", "StoredRawArrays"]

#: What the analysis calls to get a trial's raw arrays: ``(landscape, phase, result row) -> RawArrays | None``.
RawArraySource = Callable[[LandscapeData, int, pd.Series], "RawArrays | None"]


class StoredRawArrays:
    """Finds a trial's raw-array artifact in the storage and artifact store, and decodes it.

    The artifact is located by (1) the trial attribute ``TrialAttr.DIAGNOSTICS_ARTIFACT`` = ``{artifact_id,
    sha256}`` when the schema defines it and the trial has it (downloaded and sha256-checked), else (2) the trial's
    Optuna artifact record named :func:`~gcrl_hpo.storage.schema.diagnostics_filename` or, failing that, any
    ``*diagnostic*.npz`` of the trial (read without a digest to check). ``problems`` collects what went wrong (an
    unreadable or malformed artifact).
    """

    def __init__(self, storage: BaseStorage, artifact_store: Any | None) -> None:
        self.storage = storage
        self.artifact_store = artifact_store
        self.problems: list[str] = []
        self._study_ids: dict[str, int] = {}

    def __call__(self, landscape: LandscapeData, phase: int, row: pd.Series) -> RawArrays | None:
        if self.artifact_store is None:
            return None
        from optuna.artifacts import get_all_artifact_meta

        from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes

        name = str(row["study_name"])
        where = f"{landscape.name} phase {phase} config {int(row['config_index'])}"
        try:
            if name not in self._study_ids:
                self._study_ids[name] = self.storage.get_study_id_from_name(name)
            trial_id = self.storage.get_trial_id_from_study_id_trial_number(
                self._study_ids[name], int(row["trial_number"])
            )
            trial = self.storage.get_trial(trial_id)
            key = getattr(TrialAttr, "DIAGNOSTICS_ARTIFACT", None)  # the key, where the schema defines it
            ref = trial.user_attrs.get(key) if key else None
            recomputed = row.get("diagnostics_artifact")
            if row.get("diagnostics_source") == "recomputed" and isinstance(recomputed, Mapping):
                ref = recomputed  # a study artifact written by gcrl-hpo diagnose
            elif row.get("diagnostics_source") == "none":
                return None
            if isinstance(ref, Mapping) and "artifact_id" in ref and "sha256" in ref:
                data = download_bytes(self.artifact_store, str(ref["artifact_id"]), str(ref["sha256"]))
                return decode_raw_arrays(data, where)
            filename = diagnostics_filename(landscape.name, phase, int(row["config_index"]))
            metas = get_all_artifact_meta(trial, storage=self.storage)
            exact = [m for m in metas if m.filename == filename]
            loose = [m for m in metas if m.filename.endswith(".npz") and "diagnostic" in m.filename]
            metas = exact or loose
            if not metas:
                return None
            with self.artifact_store.open_reader(metas[-1].artifact_id) as reader:
                data = reader.read()
            return decode_raw_arrays(data, where)
        except (ArtifactError, RawArraysError, OSError, KeyError) as err:
            self.problems.append(f"{where}: {err}")
            return None
