"""The training core: members trained as one batched model, their checkpoints and the diagnostics a worker computes.

* :mod:`gcrl_hpo.training.train` — the batched member trainer (minibatches, steps, divergence freezing, snapshots);
* :mod:`gcrl_hpo.training.checkpoint` — member checkpoints and training snapshots (safetensors + sha256);
* :mod:`gcrl_hpo.training.diagnostics` — the per-trial extraction diagnostics computed in the worker;
* :mod:`gcrl_hpo.training.single_run` — one configuration trained and evaluated (``gcrl-hpo train``).

Evaluation rollouts are their own package, :mod:`gcrl_hpo.evaluation`, in the same layer.
"""
