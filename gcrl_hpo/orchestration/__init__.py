"""Running landscapes: the phase manager, the worker loop, phase jobs, stopping and snapshots, SLURM, the planner,
tuning.

* :mod:`gcrl_hpo.orchestration.manager` — creates and completes phases in the storage, picks each phase's best;
* :mod:`gcrl_hpo.orchestration.worker` — claims waiting trials, trains their members, stores the results;
* :mod:`gcrl_hpo.orchestration.phase_job` — one batch of members from start checkpoints to a phase's end step;
* :mod:`gcrl_hpo.orchestration.runner` — ``gcrl-hpo run``: validate, advance, train until the landscape is done;
* :mod:`gcrl_hpo.orchestration.calibration` — the calibration run behind ``[phases] calibrate = true``;
* :mod:`gcrl_hpo.orchestration.stopping` — stop requests (signals) and their deferral around storage writes;
* :mod:`gcrl_hpo.orchestration.slurm` — ``gcrl-hpo submit``: the manager and worker jobs on a SLURM cluster;
* :mod:`gcrl_hpo.orchestration.plan` — ``gcrl-hpo plan``: measured cost and time projections;
* :mod:`gcrl_hpo.orchestration.tuning` — ``gcrl-hpo tune``: Optuna's sampler and successive halving.

What a landscape *is* (its spec, design, axes, phases) lives one layer down, in :mod:`gcrl_hpo.landscape`.
"""
