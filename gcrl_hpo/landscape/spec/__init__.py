"""Landscape specs: a TOML file (or its JSON-able dict) validated into a frozen :class:`LandscapeSpec`.

The spec is typed: every section is a pydantic dataclass (:mod:`~gcrl_hpo.landscape.spec.model`) whose fields carry
their types, constraints and the rule a refusal quotes, and :func:`landscape_json_schema` publishes the file format
as a JSON Schema (``gcrl-hpo spec schema``; ``studies/landscape.schema.json``) for TOML editors.

A spec names one landscape: one agent × one OGBench dataset × one search space (η, α and up to six more axes,
:mod:`gcrl_hpo.landscape.axes`) × one Sobol design, trained for P phases (studies ``<name>/phase-<i>``). It is stored
as a study user attribute (:meth:`LandscapeSpec.to_dict`) and read back with :func:`spec_from_dict`, so every worker,
on every machine, trains exactly what was stored.

The file format (every table and key is optional except ``name``, ``agent``, ``dataset`` and ``[phases]``)::

    name = "crl-cube"                    # letters, digits, '-', '_', '.'; studies are "<name>/phase-<i>"
    agent = "crl"                        # gciql, gcivl, qrl, crl
    dataset = "cube-single-play-v0"      # an OGBench dataset name
    dataset_dir = "data"                 # optional; default OGBench's ~/.ogbench/data
    seeds = 5                            # training seeds per configuration
    device = "cuda"                      # cpu, cuda, cuda:<i>, mps, xpu
    precision = "bfloat16"               # float32 (default), bfloat16 or tf32: part of the landscape's identity

    [search_space.learning_rate]         # η
    low = 1e-6
    high = 1e-2
    log = true
    [search_space.awr_temperature]       # α
    low = 0.0
    high = 30.0
    log = false
    # Optional extra axes (at most 8 swept; η, α, then these in the fixed order of gcrl_hpo.landscape.axes):
    [search_space.expectile]             # a float AgentConfig field
    low = 0.6
    high = 0.95
    [search_space.batch_size]            # integer fields need type = "int"; step is optional
    low = 256
    high = 1024
    log = true
    type = "int"
    [search_space.sampling.value_p_randomgoal]   # one goal probability; the other two keep their ratio
    low = 0.0
    high = 0.6

    [design]
    size = 64                            # N = 2^m scrambled-Sobol points
    sobol_seed = 0

    [phases]
    steps = [78879, 157758, 236637, 315517]   # end step t_ls(i) of each phase, or:
    # calibrate = true, count = 4, max_steps = 1_000_000, threshold = 0.95, eval_steps = [...]

    [evaluation]
    episodes_per_task = 2                # × OGBench's 5 tasks = 10 episodes per member
    eval_seed = 0

    [agent_config]                       # AgentConfig fields over the agent's defaults
    batch_size = 1024

    [worker]
    members_per_worker = 64              # members (configuration × seed) one worker trains as one batch
    compile = false                      # torch.compile the batched step
    snapshot_seconds = 600               # upload the training state every 10 minutes (0: off)

    [checkpoints]
    keep = "all"                         # all, best, none

Extra axes are checked against the agent: both bounds must give a valid AgentConfig, an axis that changes parameter
shapes (``actor_width``, ``value_width``, ``latent_dim``) needs one phase, and an axis may not also be set in
``[agent_config]`` (``actor_hidden`` there still sets the depth a width axis keeps).

An axis with ``low == high`` is *pinned*: every configuration takes that value (``[search_space.awr_temperature]
low = 10.0, high = 10.0`` fixes α = 10 and sweeps η alone). The Sobol design is drawn over the swept axes only (d of
them, 1 ≤ d ≤ 8), the trials still carry the pinned value as a single-value Optuna distribution, and the analysis
leaves pinned axes out (:attr:`SearchSpace.swept_names`, :attr:`SearchSpace.pinned_names`). A pinned axis is stored
in the same form as a swept one (``{low, high, log[, type, step]}``).

Every error is a :class:`SpecError` naming the field by its dotted path, the value, and what is allowed.

The package: :mod:`~gcrl_hpo.landscape.spec.errors` (SpecError and its messages), :mod:`~.model` (how a section is
declared), :mod:`~.search_space` (Dimension, SearchSpace), :mod:`~.sections` (design, phases, evaluation, worker,
diagnostics, tuning, checkpoints), :mod:`~.agent_config` (``[agent_config]``), :mod:`~.landscape` (LandscapeSpec and
its identity), :mod:`~.files` (reading files and dicts) and :mod:`~.json_schema`.
"""

from gcrl_hpo.landscape.axes import MAX_AXES
from gcrl_hpo.landscape.spec.errors import SpecError
from gcrl_hpo.landscape.spec.files import load_spec, spec_from_dict
from gcrl_hpo.landscape.spec.json_schema import landscape_json_schema
from gcrl_hpo.landscape.spec.landscape import LandscapeSpec, execution_paths
from gcrl_hpo.landscape.spec.search_space import DIMENSION_TYPES, PARAM_NAMES, Dimension, SearchSpace
from gcrl_hpo.landscape.spec.sections import (
    CHECKPOINT_KEEP,
    MAX_DESIGN_SIZE,
    OGBENCH_TASKS,
    POLICY_DTYPES,
    PROMOTIONS,
    TUNING_SAMPLERS,
    CheckpointSpec,
    DesignSpec,
    DiagnosticsSpec,
    EvaluationSpec,
    PhaseSpec,
    TuningSpec,
    WorkerSpec,
)

__all__ = [
    "CHECKPOINT_KEEP",
    "DIMENSION_TYPES",
    "MAX_AXES",
    "MAX_DESIGN_SIZE",
    "OGBENCH_TASKS",
    "PARAM_NAMES",
    "POLICY_DTYPES",
    "PROMOTIONS",
    "TUNING_SAMPLERS",
    "CheckpointSpec",
    "DesignSpec",
    "DiagnosticsSpec",
    "Dimension",
    "EvaluationSpec",
    "LandscapeSpec",
    "PhaseSpec",
    "SearchSpace",
    "SpecError",
    "TuningSpec",
    "WorkerSpec",
    "execution_paths",
    "landscape_json_schema",
    "load_spec",
    "spec_from_dict",
]
