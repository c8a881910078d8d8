"""Diagnoses collected trials' checkpoints together (up to a member budget) and writes the results into the phase study
and the artifact store, batch by batch, so a run that stops keeps what it wrote."""

from __future__ import annotations

import datetime as _dt

import numpy as np
import optuna

from gcrl_hpo.analysis.diagnose_settings import recomputed_diagnostics_filename
from gcrl_hpo.storage.artifacts import upload_bytes
from gcrl_hpo.storage.raw_arrays import diagnostics_npz_bytes, json_diagnostics
from gcrl_hpo.storage.schema import StudyAttr, trial_record, write_study_attrs
from gcrl_hpo.training.checkpoint import MemberCheckpoint, stack_checkpoints
from gcrl_hpo.training.diagnostics import compute_diagnostics

__all__ = ["PhaseWriter", "now"]


def now() -> str:
    """The time now (UTC, ISO 8601, seconds)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


class PhaseWriter:
    """Collects trials' checkpoints up to a member budget, diagnoses them together and writes the results."""

    def __init__(self, storage, store, study, landscape, phase, agent, probe, device, state, summary) -> None:
        self.storage, self.store, self.study = storage, store, study
        self.landscape, self.phase, self.agent, self.probe, self.device = landscape, phase, agent, probe, device
        self.state, self.summary = state, summary
        self.batch: list[tuple[optuna.trial.FrozenTrial, list[MemberCheckpoint], float]] = []

    @property
    def members(self) -> int:
        return sum(len(checkpoints) for _, checkpoints, _ in self.batch)

    def add(self, trial: optuna.trial.FrozenTrial, checkpoints: list[MemberCheckpoint], w_max: float) -> None:
        """Collect ``trial``'s checkpoints (one per seed); ``w_max``: its configuration's AWR weight ceiling."""
        self.batch.append((trial, checkpoints, float(w_max)))

    def _level_temperatures(self) -> dict[str, list[float]]:
        """HIQL's α_l and α_h per member: the trial's axis value, else the agent config's, else the trial's α."""
        out: dict[str, list[float]] = {"low": [], "high": []}
        for trial, checkpoints, _ in self.batch:
            alpha = float(trial_record(trial).awr_temperature)
            for level in out:
                name = f"{level}_alpha"
                configured = getattr(self.agent.config, name)
                value = trial.params.get(name, configured if configured is not None else alpha)
                out[level].extend([float(value)] * len(checkpoints))
        return out

    def flush(self) -> int:
        """Diagnose the collected members, upload and record their results; return how many members that was."""
        if not self.batch:
            return 0
        members = self.members
        stacked = stack_checkpoints([c for _, cs, _ in self.batch for c in cs], self.device)
        alphas = [float(trial_record(t).awr_temperature) for t, cs, _ in self.batch for _ in cs]
        w_max = np.array([clip for _, cs, clip in self.batch for _ in cs], dtype=np.float64)
        result = compute_diagnostics(
            self.agent,
            stacked.params,
            self.probe,
            alphas,
            w_max=float(w_max[0]) if (w_max == w_max[0]).all() else w_max,  # one ceiling for all: a scalar
            active=stacked.diverged_at < 0,
            level_temperatures=self._level_temperatures() if self.agent.hierarchical else None,
        )
        row = 0
        for trial, checkpoints, _ in self.batch:
            rec = trial_record(trial)
            part = result.select(range(row, row + len(checkpoints)))
            row += len(checkpoints)
            blob = diagnostics_npz_bytes(part.arrays(list(rec.seeds)))
            filename = recomputed_diagnostics_filename(self.landscape, self.phase, int(rec.config_index))
            artifact_id, digest = upload_bytes(self.study, self.store, blob, filename, self.storage)
            self.state["configs"][str(rec.config_index)] = {
                "trial_number": trial.number,
                "diagnostics": json_diagnostics(part.per_member()),
                "artifact": {"artifact_id": artifact_id, "sha256": digest},
            }
            self.summary.recomputed += 1
        self.state["updated"] = now()
        write_study_attrs(self.study, **{StudyAttr.RECOMPUTED_DIAGNOSTICS: self.state})  # per batch: a stop keeps it
        self.batch.clear()
        return members
