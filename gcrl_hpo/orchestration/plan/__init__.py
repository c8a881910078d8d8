"""Know the cost first: what a landscape will take on this machine, measured before it runs (``gcrl-hpo plan``).

:func:`plan_landscape` measures, in well under a minute on the spec's device (or the one given), the pieces a
landscape's wall time and memory are made of, and projects them onto the spec's phases, worker batches and N workers.
It writes nothing: no storage is opened, no artifact, no file.

Measured (each on the real code path a worker runs)
---------------------------------------------------
- **training**: member-steps/s of :meth:`MemberTrainer.step <gcrl_hpo.training.train.MemberTrainer.step>` for the spec's
  agent
  at M = min(worker batch, cap) members (cap: 8 on a CPU, the worker batch itself on CUDA), after one warm-up step;
  with ``compile`` the compiled step, its warm-up (the compilation) reported apart and counted once per worker (the
  compiled code is cached across a worker's phase jobs). A batch of m members then trains ``steps × m / rate`` s: the
  rate measured at M is scaled **per member**.
- **memory**: on CUDA the ``torch.cuda.max_memory_allocated`` peak over the timed steps (peak statistics reset first),
  at M = 1 and at the measured M; elsewhere an accounting: the training state from the flat ``[M, P]`` tensors
  (parameters, target, both Adam moments, counters), the dataset arrays, and the tensors one eager step allocates
  (activations, gradients, the batch), **measured** by tracking every tensor the step's operators allocate and free
  (a ``TorchDispatchMode``; numpy index arrays and the allocator's caching are not counted), at M = 1 and at the
  measured M. A worker batch beyond the measured M is extrapolated as ``A·min(M, chunk) + G·M`` (member chunks
  bound the activations on a CPU; see :data:`gcrl_hpo.training.chunks.CPU_CHUNK_ELEMENTS`). The diagnostics
  afterwards need ``M × pairs`` float32 advantages; the evaluation environments live in host RAM (the RSS growth
  while building them).
- **evaluation**: a :class:`~gcrl_hpo.evaluation.RolloutEvaluator` (in-process, as a worker builds it) runs short
  rollouts of freshly initialised members twice (two episode lengths, two member counts, policy inference not
  overlapped, so env time and policy time come apart): env seconds per step and per episode (reset), and the batched
  policy call as ``c0 + c1·U`` for U members. With the live episodes per member of the real batch, the projection
  rebuilds the evaluator's rounds: L lanes (``min(episodes, max_envs)``), each round steps every lane and makes one
  policy call over every member with unfinished episodes; with overlap (≥ 2 CPUs, the evaluator's default) the two
  halves' policy calls hide behind the other half's env steps. That gives the env steps/s of each batch size, and
  evaluation = members × episodes_per_task × 5 tasks × episode length / env steps/s, an upper bound (every episode is
  counted to its time limit; a successful one ends earlier). Building the lanes is a one-off per worker.
- **diagnostics**: :func:`~gcrl_hpo.training.diagnostics.compute_diagnostics` on a reduced probe (one batch of 32
  anchors with
  the spec's negatives), scaled per member and per (anchor, goal) pair to the spec's probe, plus building that probe
  (once per phase job); **checkpoints**: serialising one member (bytes and seconds, per member).

Projection
----------
A phase trains ``end − start`` steps (phase 1 from step 0; a calibrated spec: ``max_steps`` split into ``count``
equal phases, the longest the calibration can give, plus the calibration run itself: ``seeds`` members to
``max_steps`` with an evaluation at every step of its grid). Its ``design × seeds`` members are claimed in batches of
⌊members_per_worker / seeds⌋ whole configurations (``ceil(design / that)`` batches, the last one possibly smaller);
with N workers the batches run in ``ceil(batches / N)`` rounds, a round as long as its largest batch, phases one after
another. The total adds the one-offs (building the evaluation envs, compilation) once.

Structural axes
---------------
A d-dimensional landscape's per-member axes (η, α, :data:`~gcrl_hpo.agents.hyper.MEMBER_HYPER_FIELDS`) change no
cost. Its structural axes (:data:`~gcrl_hpo.landscape.axes.STRUCTURAL_FIELDS`: network widths, batch size, latent
size) do, and only configurations of one structure share a worker batch. Every measurement is then made on the
**costliest structure** (:func:`costliest_config`: each structural axis at its largest value in the design, or at its
upper bound for a tuning study), so the times and the memory are upper bounds for every cheaper structure, and the
phase's batches replay the workers' claims over the design (:func:`structure_batches`). The plan says so.

Modules
-------
- ``planner``: :func:`plan_landscape`, composing the modules below;
- ``results``: the result model (the measured rates and costs, a phase's projection, the whole plan);
- ``formatting``: durations, bytes and structures written for people;
- ``measure_training``, ``measure_evaluation``, ``measure_diagnostics``: the torch measurements;
- ``cache``: :class:`MeasurementCache`, the measurements' reuse across plans;
- ``projection``: worker batches and the wall times of every phase;
- ``memory``: the memory of one member and of a worker batch, and the largest batch that fits;
- ``structure``: the costliest structure and the batches of one structure;
- ``machine``: device and host-memory probes;
- ``data``: dataset files, synthetic data of a dataset's sizes, the env's sizes;
- ``errors``: ``PlanError``.
"""

from __future__ import annotations

from gcrl_hpo.orchestration.plan.cache import MeasurementCache
from gcrl_hpo.orchestration.plan.data import dataset_files_missing
from gcrl_hpo.orchestration.plan.formatting import format_bytes, format_seconds
from gcrl_hpo.orchestration.plan.planner import plan_landscape
from gcrl_hpo.orchestration.plan.projection import batch_sizes
from gcrl_hpo.orchestration.plan.structure import costliest_config, structure_batches

__all__ = [
    "MeasurementCache",
    "batch_sizes",
    "costliest_config",
    "dataset_files_missing",
    "format_bytes",
    "format_seconds",
    "plan_landscape",
    "structure_batches",
]
