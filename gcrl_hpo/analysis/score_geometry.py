"""The state–goal score geometry of a configuration: its scores over the ``n × n`` cross-product of the states and
goals of one validation batch against their distance, and the study artifact that stores it.

:func:`score_geometry` computes it for stacked members (:meth:`Agent.goal_score`); a :class:`ScoreGeometry` holds one
trial's seeds, with their correlations of score against distance, and round-trips through its NPZ artifact
(:meth:`ScoreGeometry.npz_bytes`, :func:`read_score_geometry`; the file name: :func:`score_geometry_filename`).
``gcrl-hpo diagnose`` (:mod:`gcrl_hpo.analysis.diagnose`) computes and stores it for each phase's best configuration;
:func:`stored_score_geometries` reads a landscape's back and :func:`score_geometry_plot` draws them.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from gcrl_hpo.agents.base import Agent
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.storage.artifacts import ArtifactError, download_bytes
from gcrl_hpo.storage.schema import StudyAttr
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches

__all__ = [
    "SCORE_GEOMETRY_FORMAT",
    "ScoreGeometry",
    "read_score_geometry",
    "score_geometry",
    "score_geometry_filename",
    "score_geometry_plot",
    "stored_score_geometries",
]

#: Format tag of the score-geometry artifact.
SCORE_GEOMETRY_FORMAT = "gcrl_hpo.score_geometry/1"


def score_geometry_filename(landscape: str, phase: int) -> str:
    return f"{landscape}_phase-{phase}_score-geometry.npz"


@dataclass
class ScoreGeometry:
    """The score geometry of one trial's seeds: ``distance [n·n]`` (shared) and ``score [S, n·n]``."""

    trial_number: int
    config_index: int
    seeds: tuple[int, ...]
    distance: np.ndarray
    score: np.ndarray
    distance_kind: str  # "xy" or "l2"

    def correlations(self) -> dict[str, float]:
        """Pearson and Spearman r of score vs. distance, pooled over the seeds (finite pairs only)."""
        from scipy import stats

        x = np.tile(self.distance, self.score.shape[0])
        y = self.score.reshape(-1)
        keep = np.isfinite(x) & np.isfinite(y)
        if keep.sum() < 3 or np.ptp(y[keep]) == 0 or np.ptp(x[keep]) == 0:
            return {"pearson_r": math.nan, "spearman_r": math.nan}
        return {
            "pearson_r": float(stats.pearsonr(x[keep], y[keep])[0]),
            "spearman_r": float(stats.spearmanr(x[keep], y[keep])[0]),
        }

    def npz_bytes(self) -> bytes:
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer,
            format=np.array(SCORE_GEOMETRY_FORMAT),
            trial_number=np.array(self.trial_number),
            config_index=np.array(self.config_index),
            seeds=np.asarray(self.seeds, dtype=np.int64),
            distance=self.distance.astype(np.float32),
            score=self.score.astype(np.float32),
            distance_kind=np.array(self.distance_kind),
        )
        return buffer.getvalue()


def read_score_geometry(data: bytes) -> ScoreGeometry:
    """Decode a score-geometry artifact (no pickles)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    if str(arrays.get("format", "")) != SCORE_GEOMETRY_FORMAT:
        raise GcrlHpoError(f"not a score-geometry artifact of format {SCORE_GEOMETRY_FORMAT!r}")
    return ScoreGeometry(
        trial_number=int(arrays["trial_number"]),
        config_index=int(arrays["config_index"]),
        seeds=tuple(int(s) for s in arrays["seeds"]),
        distance=arrays["distance"],
        score=arrays["score"],
        distance_kind=str(arrays["distance_kind"]),
    )


@torch.no_grad()
def score_geometry(
    agent: Agent, params: torch.Tensor, probe: DiagnosticBatches, size: int, xy_dims: int | None
) -> tuple[np.ndarray, np.ndarray, str]:
    """Scores of the ``size × size`` cross-product of the first validation batch's states and matched goals.

    Returns ``(distance [size²], score [M, size²], kind)``: pair ``(i, j)`` at ``i · size + j`` is state s_i with goal
    g_j; the distance is that of the xy positions for mazes (``kind = "xy"``), else of the full observations (``"l2"``).
    """
    n = min(int(size), probe.batch_size)  # one validation batch
    states = probe.observations[:n]
    goals = probe.matched_goals[:n]
    members = int(params.shape[0])
    view = agent.layout.unpack(params)
    s = states.repeat_interleave(n, dim=0)  # s_i repeated for every goal
    g = goals.repeat(n, 1)
    scores = []
    step = max(1, (1 << 22) // max(1, members * 512))
    for lo in range(0, n * n, step):
        hi = min(lo + step, n * n)
        block = agent.goal_score(
            view,
            s[lo:hi].unsqueeze(0).expand(members, -1, -1),
            g[lo:hi].unsqueeze(0).expand(members, -1, -1),
        )
        scores.append(block.float())
    score = torch.cat(scores, dim=1).cpu().numpy()
    dims = slice(0, xy_dims) if xy_dims is not None else slice(None)
    distance = torch.linalg.vector_norm(s[:, dims] - g[:, dims], dim=-1).cpu().numpy()
    return distance, score, "xy" if xy_dims is not None else "l2"


def stored_score_geometries(record: Any, store: Any) -> tuple[dict[int, ScoreGeometry], list[str]]:
    """The score geometries ``gcrl-hpo diagnose`` stored for a landscape (``record``: its
    :class:`~gcrl_hpo.storage.schema.LandscapeRecord`), by phase, and the problems met reading them."""
    out, problems = {}, []
    for phase in record.phases:
        entry = (phase.user_attrs.get(StudyAttr.RECOMPUTED_DIAGNOSTICS) or {}).get("score_geometry")
        ref = (entry or {}).get("artifact")
        if not ref:
            continue
        try:
            out[phase.phase] = read_score_geometry(download_bytes(store, ref["artifact_id"], ref["sha256"]))
        except (ArtifactError, GcrlHpoError, OSError, KeyError, ValueError) as err:
            problems.append(f"phase {phase.phase}: score geometry unreadable ({err})")
    return out, problems


def score_geometry_plot(landscape: str, agent: str, dataset: str, geometries: dict[int, ScoreGeometry]) -> Any:
    """The hexbin figure (:func:`~gcrl_hpo.analysis.diagnostic_figures.score_geometry_figure`) of ``geometries``,
    one panel per phase."""
    from gcrl_hpo.analysis.diagnostic_figures import score_geometry_figure

    kinds = {g.distance_kind for g in geometries.values()}
    label = "xy distance ‖p(s) − p(g)‖" if kinds == {"xy"} else "‖s − g‖₂"
    panels = [(f"phase {p}: config {g.config_index}", g.distance, g.score) for p, g in sorted(geometries.items())]
    n = max(int(math.isqrt(g.distance.shape[0])) for g in geometries.values())
    title = f"{landscape}: {agent.upper()} on {dataset}\nbest configuration per phase, {n} × {n} states × goals"
    return score_geometry_figure(panels, label, title)
