"""What a ``gcrl-hpo diagnose`` run takes and gives: its probe settings, the summary of each phase and of the run, and
the name of a configuration's recomputed raw arrays in the artifact store."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gcrl_hpo.analysis.score_geometry import ScoreGeometry
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.spec import LandscapeSpec
from gcrl_hpo.metrics.goal_discrimination import PAPER_K

__all__ = ["DiagnoseSettings", "DiagnoseSummary", "PhaseDiagnoseSummary", "recomputed_diagnostics_filename"]


def recomputed_diagnostics_filename(landscape: str, phase: int, config_index: int) -> str:
    return f"{landscape}_phase-{phase}_config-{config_index}_diagnostics-recomputed.npz"


@dataclass(frozen=True)
class DiagnoseSettings:
    """The probe of a recomputation (defaults: the paper's M_b = 10 batches of B = 256 anchors, each ranked against
    the B × B cross-goal matrix of its batch, ``negatives="cross"``, K = B − 1; ``"random"`` draws ``num_negatives``
    uniformly random valid states instead).

    ``geometry_size`` is n of the n × n score-geometry cross-product (256 in the paper; at most ``batch_size``).
    """

    num_batches: int = 10
    batch_size: int = 256
    num_negatives: int = PAPER_K
    negatives: str = "cross"
    seed: int = 0
    geometry_size: int = 256

    @classmethod
    def from_spec(cls, spec: LandscapeSpec, **overrides: Any) -> DiagnoseSettings:
        """The landscape's own ``[diagnostics]`` probe (batches, batch size, the kind of negatives and K: what its
        workers used), with ``overrides`` (``None`` values ignored). ``gcrl-hpo diagnose`` overrides the kind with
        the paper's ``"cross"`` unless told otherwise."""
        base = {
            "num_batches": spec.diagnostics.batches,
            "batch_size": spec.diagnostics.batch_size,
            "num_negatives": spec.diagnostics.negatives,
            "negatives": spec.diagnostics.negative_goals,
        }
        base.update({k: v for k, v in overrides.items() if v is not None})
        settings = cls(**base)
        settings.validate()
        return settings

    def validate(self) -> None:
        for name in ("num_batches", "batch_size", "num_negatives", "geometry_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise GcrlHpoError(f"diagnose: {name} = {value!r} must be a positive integer")
        if self.negatives not in ("random", "cross"):
            raise GcrlHpoError(f"diagnose: negatives = {self.negatives!r} must be 'random' or 'cross'")
        if self.negatives == "cross" and self.batch_size < 2:
            raise GcrlHpoError("diagnose: 'cross' negatives need a batch size of at least 2")

    def to_dict(self, w_max: float) -> dict[str, Any]:
        """The settings as stored; ``w_max``: the spec's base w_max (a w_max axis clips each member at its own)."""
        return {
            "num_batches": self.num_batches,
            "batch_size": self.batch_size,
            "num_negatives": self.batch_size - 1 if self.negatives == "cross" else self.num_negatives,
            "negatives": self.negatives,
            "seed": self.seed,
            "w_max": float(w_max),
        }


@dataclass
class PhaseDiagnoseSummary:
    phase: int
    recomputed: int = 0
    reused: int = 0
    skipped: dict[int, str] = field(default_factory=dict)
    geometry: dict[str, Any] | None = None
    seconds: float = 0.0


@dataclass
class DiagnoseSummary:
    landscape: str
    settings: dict[str, Any]
    fingerprint: str
    phases: list[PhaseDiagnoseSummary]
    geometries: dict[int, ScoreGeometry]
    agent: str = ""
    dataset: str = ""
