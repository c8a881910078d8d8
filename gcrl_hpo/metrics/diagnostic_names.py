"""The names of the policy-extraction diagnostics (paper, "Analysis Protocol"): the keys under which the workers store
a trial's diagnostics and the analysis reads them, and which of them apply only to AWR policy extraction.

The formulas are in :mod:`gcrl_hpo.metrics.goal_discrimination` (FR-AUC, Gap, MRR) and
:mod:`gcrl_hpo.metrics.awr_concentration` (ESS, Top-5, Sat).
"""

from __future__ import annotations

__all__ = [
    "AWR_ONLY_DIAGNOSTICS",
    "DIAGNOSTIC_NAMES",
    "LEVEL_DIAGNOSTIC_NAMES",
    "TRAINING_DIAGNOSTIC_NAMES",
    "TRAIN_ESS",
    "TRAIN_ESS_256",
]

#: The per-member scalar diagnostics, in the order of the paper's table: the keys of the trial attribute
#: ``diagnostics`` (``{name: [value per seed]}``) that the workers write and the analysis reads.
DIAGNOSTIC_NAMES: tuple[str, ...] = ("fr_auc", "gap", "mrr", "ess", "top5", "saturation")
#: HIQL's diagnostics of each level's AWR weights on the probe: ESS, Top-5 and Sat of w = min{exp(α_l A_l), w_max}
#: (``low_*``: A_l = V(s', w) − V(s, w) towards the anchor's subgoal w) and of min{exp(α_h A_h), w_max} (``high_*``:
#: A_h = V(t, g⁺) − V(s, g⁺) towards the matched goal from its subgoal target t); only HIQL's trials carry them.
LEVEL_DIAGNOSTIC_NAMES: tuple[str, ...] = (
    "low_ess",
    "low_top5",
    "low_saturation",
    "high_ess",
    "high_top5",
    "high_saturation",
)
#: The per-seed training-time ESS: of the AWR weights of the member's last training minibatch of the phase, at its full
#: size (table 3 reads it for landscapes whose trials do not store :data:`TRAIN_ESS_256`).
TRAIN_ESS = "train_ess"
#: The same ESS on a fixed subset of the minibatch's first 256 samples (all of it when smaller): the paper's B = 256.
TRAIN_ESS_256 = "train_ess_256"
#: The diagnostics only a training run can give (``gcrl-hpo diagnose`` recomputes the others from checkpoints).
TRAINING_DIAGNOSTIC_NAMES: tuple[str, ...] = (TRAIN_ESS, TRAIN_ESS_256)
#: The diagnostics of the AWR weights w = min{exp(α A), w_max}: they apply only to AWR policy extraction (a DDPG+BC
#: member weighs no samples; its workers store them as NaN and the tables show "n/a"). FR-AUC, Gap and MRR read the
#: critic's advantages and apply to every extractor.
AWR_ONLY_DIAGNOSTICS: tuple[str, ...] = ("ess", "top5", "saturation", TRAIN_ESS, TRAIN_ESS_256)
