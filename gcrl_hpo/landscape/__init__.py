"""What a landscape is: its spec (identity and execution), the Sobol design, its axes, phases and numerics revisions.

``load_spec(path)`` reads a landscape TOML into a :class:`LandscapeSpec`; ``landscape_design(spec)`` draws its
configuration set C; ``spec.phases.end_steps(...)`` gives the phase end steps t_ls(i).
"""

from __future__ import annotations

from gcrl_hpo.landscape.design import (
    DesignPoint,
    design_from_dicts,
    landscape_design,
    map_unit,
    sobol_design,
    sobol_unit_points,
)
from gcrl_hpo.landscape.phases import (
    PAPER_DATASETS,
    PAPER_EVAL_STEPS_THOUSANDS,
    PAPER_PHASE_STEPS,
    CalibrationError,
    PhaseError,
    calibrated_phase_steps,
    paper_eval_steps,
    paper_phase_steps,
    progress_step,
    split_phases,
)
from gcrl_hpo.landscape.spec import (
    PARAM_NAMES,
    CheckpointSpec,
    DesignSpec,
    Dimension,
    EvaluationSpec,
    LandscapeSpec,
    PhaseSpec,
    SearchSpace,
    SpecError,
    WorkerSpec,
    load_spec,
    spec_from_dict,
)

__all__ = [
    "PAPER_DATASETS",
    "PAPER_EVAL_STEPS_THOUSANDS",
    "PAPER_PHASE_STEPS",
    "PARAM_NAMES",
    "CalibrationError",
    "CheckpointSpec",
    "DesignPoint",
    "DesignSpec",
    "Dimension",
    "EvaluationSpec",
    "LandscapeSpec",
    "PhaseError",
    "PhaseSpec",
    "SearchSpace",
    "SpecError",
    "WorkerSpec",
    "calibrated_phase_steps",
    "design_from_dicts",
    "landscape_design",
    "load_spec",
    "map_unit",
    "paper_eval_steps",
    "paper_phase_steps",
    "progress_step",
    "sobol_design",
    "sobol_unit_points",
    "spec_from_dict",
    "split_phases",
]
