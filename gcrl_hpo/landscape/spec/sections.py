"""The spec's tables besides the search space: ``[design]``, ``[phases]``, ``[evaluation]``, ``[worker]``,
``[diagnostics]``, ``[tuning]`` and ``[checkpoints]``, each a validated section."""

from __future__ import annotations

import typing
from collections.abc import Sequence
from typing import Annotated, Any, Literal

from gcrl_hpo.landscape.phases import (
    PAPER_MAX_STEPS,
    PAPER_PHASE_COUNT,
    PAPER_THRESHOLD,
    PhaseError,
    calibrated_phase_steps,
    halving_size,
    paper_eval_steps,
)
from gcrl_hpo.landscape.spec.errors import SpecError, invalid
from gcrl_hpo.landscape.spec.model import FiniteFloat, StrictBool, StrictInt, dump, execution, rule, spec_section

__all__ = [
    "CHECKPOINT_KEEP",
    "MAX_DESIGN_SIZE",
    "OGBENCH_TASKS",
    "POLICY_DTYPES",
    "PROMOTIONS",
    "TUNING_SAMPLERS",
    "CheckpointSpec",
    "DesignSpec",
    "DiagnosticsSpec",
    "EvaluationSpec",
    "PhaseSpec",
    "TuningSpec",
    "WorkerSpec",
]

#: Checkpoint retention policies (see :class:`CheckpointSpec`).
CHECKPOINT_KEEP: tuple[str, ...] = ("all", "best", "none")
#: Evaluation tasks per OGBench environment.
OGBENCH_TASKS = 5
#: The largest design (2^16 configurations): beyond it the storage and the analysis stop being practical.
MAX_DESIGN_SIZE = 1 << 16
#: Precisions of policy inference (:attr:`EvaluationSpec.policy_dtype`).
POLICY_DTYPES = ("float64", "float32")
#: Optuna samplers ``gcrl-hpo tune`` can propose configurations with.
TUNING_SAMPLERS: tuple[str, ...] = ("tpe", "gp", "cmaes", "random", "sobol")
#: How a tuning study's phase i+1 chooses its configurations and where they start.
PROMOTIONS: tuple[str, ...] = ("halving", "best")

_STEPS = "must be a non-empty list of strictly increasing integers ≥ 1"


def _at_least(minimum: int) -> Any:
    return rule(f"must be an integer ≥ {minimum}", ge=minimum)


def _check_steps(name: str, value: Sequence[int]) -> tuple[int, ...]:
    if not value or value[0] < 1 or any(b <= a for a, b in zip(value, value[1:], strict=False)):
        raise invalid(name, value, _STEPS)
    return tuple(value)


@spec_section
class DesignSpec:
    """The configuration set C: N = ``size`` = 2^m scrambled-Sobol points drawn with ``sobol_seed``."""

    size: Annotated[StrictInt, rule("must be a power of two 2^m ≥ 2 (2, 4, 8, 16, 32, 64, 128, …)")] = 64
    sobol_seed: Annotated[StrictInt, _at_least(0)] = 0

    def __post_init__(self) -> None:
        if self.size < 2 or self.size & (self.size - 1):
            raise invalid("size", self.size, "must be a power of two 2^m ≥ 2 (2, 4, 8, 16, 32, 64, 128, …)")
        if self.size > MAX_DESIGN_SIZE:
            raise invalid(
                "size",
                self.size,
                f"must be at most 2^16 = {MAX_DESIGN_SIZE} configurations (the paper uses 64; every configuration is "
                "one trial per phase)",
            )

    @property
    def m(self) -> int:
        """log2 of the design size."""
        return self.size.bit_length() - 1

    def to_dict(self) -> dict[str, Any]:
        return dump(self)


@spec_section
class PhaseSpec:
    """How the phase end steps t_ls(1..P) are set: given (``steps``) or calibrated (``calibrate = true``).

    Calibration trains the agent's default configuration for ``max_steps``, evaluates it at ``eval_steps`` (default:
    the paper's grid scaled to ``max_steps``, :func:`~gcrl_hpo.landscape.phases.paper_eval_steps`), and splits the
    last step reaching ``threshold`` × the final success into ``count`` equal phases
    (:func:`~gcrl_hpo.landscape.phases.calibrated_phase_steps`). The calibration fields are unused with ``steps``.
    """

    steps: Annotated[tuple[StrictInt, ...] | None, rule(_STEPS)] = None
    calibrate: Annotated[StrictBool, rule("must be true or false")] = False
    count: Annotated[StrictInt, _at_least(1)] = PAPER_PHASE_COUNT
    max_steps: Annotated[StrictInt, rule("must be an integer ≥ count")] = PAPER_MAX_STEPS
    threshold: Annotated[FiniteFloat, rule("must lie in (0, 1] (the paper's 0.95)")] = PAPER_THRESHOLD
    eval_steps: Annotated[tuple[StrictInt, ...], rule(_STEPS)] = ()

    def __post_init__(self) -> None:
        if self.steps is not None and self.calibrate:
            raise invalid("calibrate", True, "give either steps = [...] or calibrate = true, not both")
        if self.steps is None and not self.calibrate:
            raise SpecError(
                None,
                "no phase end steps: give steps = [t_1, …, t_P] (e.g. the paper's table) or calibrate = true",
            )
        if self.steps is not None:
            object.__setattr__(self, "steps", _check_steps("steps", self.steps))
            return
        if self.max_steps < self.count:
            raise invalid("max_steps", self.max_steps, f"must be an integer ≥ count = {self.count}")
        if not 0.0 < self.threshold <= 1.0:
            raise invalid("threshold", self.threshold, "must lie in (0, 1] (the paper's 0.95)")
        object.__setattr__(self, "threshold", float(self.threshold))
        if self.eval_steps:
            eval_steps = list(_check_steps("eval_steps", self.eval_steps))
        else:
            eval_steps = paper_eval_steps(self.max_steps)
        if eval_steps[-1] != self.max_steps:
            raise invalid("eval_steps", self.eval_steps, f"must end at max_steps = {self.max_steps}")
        object.__setattr__(self, "eval_steps", tuple(eval_steps))

    @property
    def num_phases(self) -> int:
        """P: ``len(steps)``, or ``count`` when calibrated."""
        return len(self.steps) if self.steps is not None else self.count

    def end_steps(self, eval_steps: Sequence[int] | None = None, success: Sequence[float] | None = None) -> list[int]:
        """The phase end steps: the given ``steps``, or calibrated from the reference curve.

        With ``calibrate = true`` the reference curve ``(eval_steps, success)`` is required (it is measured on
        ``eval_steps``); with explicit steps it must not be given (:class:`~gcrl_hpo.landscape.phases.PhaseError`).
        """
        if self.steps is not None:
            if eval_steps is not None or success is not None:
                raise PhaseError("the spec gives its phase steps; a calibration curve is not used, do not pass one")
            return list(self.steps)
        if eval_steps is None or success is None:
            raise PhaseError(
                "the spec calibrates its phases (calibrate = true): "
                "pass the reference run's curve (eval_steps, success)"
            )
        return calibrated_phase_steps(eval_steps, success, self.count, self.threshold)

    def to_dict(self) -> dict[str, Any]:
        if self.steps is not None:
            return {"steps": list(self.steps)}
        calibrated = dump(self)
        del calibrated["steps"]
        return calibrated


@spec_section
class EvaluationSpec:
    """Evaluation of each member: ``episodes_per_task`` episodes in each of OGBench's 5 tasks, seeded by ``eval_seed``.

    The default 2 gives the paper's K = 10 evaluation episodes per member. ``max_episode_steps`` shortens the
    environment's time limit (OGBench's: 1000 for mazes, 200 cube-single, …); leave it out for the benchmark's own.
    ``policy_dtype`` is the precision of policy inference: ``"float64"`` (default) makes every episode independent of
    which members share the batch and of the machine's matrix kernels (:mod:`gcrl_hpo.evaluation`); ``"float32"`` is
    about twice as fast for large actors on a CPU (the calls read every member's weights) but a retried or
    differently batched trial may then differ in the last bit of an action.
    """

    episodes_per_task: Annotated[StrictInt, _at_least(1)] = 2
    eval_seed: Annotated[StrictInt, _at_least(0)] = 0
    max_episode_steps: Annotated[StrictInt | None, _at_least(1)] = None
    policy_dtype: Annotated[Literal["float64", "float32"], rule('must be one of "float64", "float32"')] = "float64"

    @property
    def torch_policy_dtype(self) -> Any:
        import torch

        return getattr(torch, self.policy_dtype)

    @property
    def episodes_per_member(self) -> int:
        """K, the evaluation episodes per member over OGBench's 5 tasks."""
        return OGBENCH_TASKS * self.episodes_per_task

    def to_dict(self) -> dict[str, Any]:
        return dump(self, omit_defaults=("max_episode_steps", "policy_dtype"))


@spec_section
class WorkerSpec:
    """How much one worker trains at once: at most ``members_per_worker`` members (configuration × seed pairs).

    A worker claims whole trials (all seeds of a configuration), so it claims at most
    :meth:`LandscapeSpec.trials_per_claim` = ⌊members_per_worker / seeds⌋ trials at a time. ``compile`` runs the
    batched step through ``torch.compile`` (worth it for long phases; tens of seconds of compilation per worker).
    ``snapshot_seconds``: every this many seconds a worker uploads its whole batched training state as a snapshot
    artifact of the trials it trains, so a preempted or released trial resumes from there (0: no snapshots).
    ``storage_outage_seconds``: how long a worker or manager retries its storage calls through a lost connection (a
    database restart, a failover) before it gives up with exit code 75 (0: at the first failure).
    ``env_workers``: processes that step the evaluation environments (0: the worker's own process; 2 on an idle
    2-core machine steps a maze's episodes about 1.4× faster, after a few seconds of start-up once per worker).
    All five are execution settings (:mod:`gcrl_hpo.landscape.execution`): each machine may choose its own.
    """

    members_per_worker: Annotated[StrictInt, execution("must be an integer ≥ 1", ge=1)] = 64
    compile: Annotated[StrictBool, execution("must be true or false")] = False
    snapshot_seconds: Annotated[FiniteFloat, execution("must be ≥ 0 (seconds; 0 turns snapshots off)", ge=0)] = 600.0
    storage_outage_seconds: Annotated[
        FiniteFloat, execution("must be ≥ 0 (seconds; 0 gives up at the first lost connection)", ge=0)
    ] = 300.0
    env_workers: Annotated[StrictInt, execution("must be an integer ≥ 0 (0: in the worker's own process)", ge=0)] = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "snapshot_seconds", float(self.snapshot_seconds))
        object.__setattr__(self, "storage_outage_seconds", float(self.storage_outage_seconds))

    def to_dict(self) -> dict[str, Any]:
        return dump(self, omit_defaults=("env_workers",))


@spec_section
class DiagnosticsSpec:
    """The probe of the extraction diagnostics: ``batches`` validation batches of ``batch_size`` anchors (the paper:
    10 × 256), each anchor's matched goal ranked against negatives of the kind ``negative_goals``:

    * ``"cross"`` (the default, the paper's implementation): the ``B × B`` cross-goal matrix of the batch, i.e. the
      other anchors' matched goals, K = ``batch_size`` − 1 (255 at B = 256); ``negatives`` is then K and need not be
      given;
    * ``"random"``: ``negatives`` = K uniformly random valid states of the ``-val`` split per anchor (default 255).

    ``negatives`` = K without ``negative_goals`` means K random goals, so a stored spec that carries ``negatives``
    and no ``negative_goals`` reads back as ``"random"``; a spec that names neither gets ``"cross"``. Both fields are
    identity (they change the numbers). Smaller probes cost proportionally less (M × batches × batch_size × (K + 1)
    advantage evaluations)."""

    #: The kinds of negatives; the paper's K for random ones.
    NEGATIVE_GOALS: typing.ClassVar[tuple[str, ...]] = ("cross", "random")
    PAPER_NEGATIVES: typing.ClassVar[int] = 255

    batches: Annotated[StrictInt, _at_least(1)] = 10
    batch_size: Annotated[StrictInt, _at_least(2)] = 256
    negatives: Annotated[StrictInt | None, _at_least(1)] = None
    negative_goals: Annotated[
        Literal["cross", "random"] | None,
        rule('must be one of "cross", "random" (cross: the paper\'s B × B matrix)'),
    ] = None

    def __post_init__(self) -> None:
        kind = self.negative_goals
        if kind is None:
            kind = "random" if self.negatives is not None else "cross"
        if kind == "cross":
            if self.negatives is not None and self.negatives != self.batch_size - 1:
                raise invalid(
                    "negatives",
                    self.negatives,
                    f'with negative_goals = "cross" the negatives are the other batch_size − 1 = '
                    f"{self.batch_size - 1} anchors' goals; leave negatives out (or use negative_goals = "
                    '"random" for K random goals)',
                )
            negatives = self.batch_size - 1
        else:
            negatives = self.PAPER_NEGATIVES if self.negatives is None else self.negatives
        object.__setattr__(self, "negative_goals", kind)
        object.__setattr__(self, "negatives", negatives)

    def to_dict(self) -> dict[str, Any]:
        return dump(self)


@spec_section
class TuningSpec:
    """``[tuning]``: phase-wise HPO with an Optuna sampler (``gcrl-hpo tune``) instead of a fixed design.

    Attributes:
        sampler: ``tpe`` (Optuna's TPESampler, constant liar), ``gp``, ``cmaes``, ``random`` or ``sobol``
            (QMCSampler): what proposes configurations in the search space.
        trials: configurations of phase 1 (``halving``) or of every phase (``best``).
        promotion: ``halving`` (successive halving: phase i+1 keeps the top ⌈n_i / reduction⌉ configurations of
            phase i, each continuing its own checkpoints) or ``best`` (the paper's rule: phase i+1 proposes
            ``trials`` new configurations, each starting from phase i's best trial's checkpoints).
        reduction: halving's η ≥ 2.
        sampler_seed: the sampler's seed (each proposal batch's sampler is seeded by it, the phase and the batch's
            first trial number, so a single tuner is reproducible and parallel tuners differ).
    """

    sampler: Annotated[
        Literal["tpe", "gp", "cmaes", "random", "sobol"], rule(f"must be one of {', '.join(TUNING_SAMPLERS)}")
    ] = "tpe"
    trials: Annotated[StrictInt, _at_least(1)] = 16
    promotion: Annotated[
        Literal["halving", "best"],
        rule(
            "must be 'halving' (successive halving: keep the top 1/reduction, each from its own checkpoint) or "
            "'best' (every configuration of phase i+1 starts from phase i's best)"
        ),
    ] = "halving"
    reduction: Annotated[StrictInt, _at_least(2)] = 3
    sampler_seed: Annotated[StrictInt, _at_least(0)] = 0

    def phase_size(self, phase: int) -> int:
        """How many configurations phase ``phase`` (1-based) trains: ``trials``, or under halving
        n_1 = ``trials``, n_(i+1) = ⌈n_i / reduction⌉."""
        return halving_size(self.trials, self.reduction, phase) if self.promotion == "halving" else self.trials

    def to_dict(self) -> dict[str, Any]:
        return dump(self)


@spec_section
class CheckpointSpec:
    """Which member checkpoints are kept in the artifact store once a phase is complete.

    * ``"all"`` (default): every member checkpoint of every phase (any trial can be resumed or inspected later);
    * ``"best"``: per phase, only the best trial's member checkpoints (phase i's best is phase i+1's start; the final
      phase's best is the landscape's result); the others are deleted when the phase completes;
    * ``"none"``: only what the next phase still needs to start (the best trial's checkpoints of the last completed
      phase, deleted when the following phase completes); after the final phase nothing is kept.
    """

    keep: Annotated[Literal["all", "best", "none"], rule('must be one of "all", "best", "none"')] = "all"

    def to_dict(self) -> dict[str, Any]:
        return dump(self)
