"""The training core: members trained as one batched model, their checkpoints and the diagnostics a worker computes.

* :mod:`gcrl_hpo.training.train` — the batched member trainer (minibatches, steps, divergence freezing, snapshots);
* :mod:`gcrl_hpo.training.checkpoint` — member checkpoints (safetensors + sha256);
* :mod:`gcrl_hpo.training.snapshot` — training snapshots, several members' checkpoints at one step in one file;
* :mod:`gcrl_hpo.training.diagnostic_probe` — the fixed probe data of the diagnostics (anchors, goals, negatives);
* :mod:`gcrl_hpo.training.diagnostics` — the per-trial extraction diagnostics computed in the worker on that probe
  (HIQL's per-level ones in :mod:`gcrl_hpo.training.level_diagnostics`);
* :mod:`gcrl_hpo.training.single_run` — one configuration trained and evaluated (``gcrl-hpo train``).

Evaluation rollouts are their own package, :mod:`gcrl_hpo.evaluation`, in the same layer.
"""
