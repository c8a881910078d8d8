"""Hyperparameters that may differ between the members of one batched model (besides η and α).

A landscape over more axes than (η, α) sweeps other :class:`~gcrl_hpo.agents.base.AgentConfig` fields. Those named
here change no tensor shape, so members with different values still train as one model: each member carries its own
value (:attr:`gcrl_hpo.train.Member.hyper`) and the losses, the target update and the goal sampler read it per member.
Every other field (network widths, batch size, latent size) is structural: members of one batch share it.

Names are ``AgentConfig`` field names; goal-sampling probabilities are ``sampling.<GoalSamplingConfig field>``.
"""

from __future__ import annotations

#: Scalar fields a member may carry its own value of, in this order.
MEMBER_HYPER_FIELDS: tuple[str, ...] = (
    "expectile",
    "discount",
    "tau",
    "w_max",
    "dual_margin",
    "sampling.value_p_curgoal",
    "sampling.value_p_trajgoal",
    "sampling.value_p_randomgoal",
    "sampling.actor_p_curgoal",
    "sampling.actor_p_trajgoal",
    "sampling.actor_p_randomgoal",
)

__all__ = ["MEMBER_HYPER_FIELDS"]
