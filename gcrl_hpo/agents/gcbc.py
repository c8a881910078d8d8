"""GCBC: goal-conditioned behaviour cloning, the floor of OGBench's tables (OGBench ``impls/agents/gcbc.py``).

Networks: the actor alone (:mod:`gcrl_hpo.agents.awr`'s Gaussian MLP on ``[s, g]``, σ = 1). No value, no target.

Loss: ``L_π = −mean_B log π(a | s, g_π)``, with the actor goals ``g_π`` of the sampler (OGBench's GCBC draws them
uniformly from the rest of the trajectory: ``actor_p_trajgoal = 1``, ``actor_geom_sample = false``, the defaults of
:class:`~gcrl_hpo.data.goal_sampling.GoalSamplingConfig`). It is AWR with every weight 1 (α = 0), and no α enters it:
a GCBC landscape sweeps η or other axes, never α.

GCBC has no value and no advantage: :attr:`~GCBC.has_value` is false, :meth:`~GCBC.advantage` and
:meth:`~GCBC.goal_score` raise :class:`NoValueError`, and the diagnostics built on them do not apply.

Precision (bfloat16): the actor's hidden layers run in bfloat16 as every agent's do (:mod:`gcrl_hpo.agents.awr`);
the mean head, the log-probability and its mean stay float32.
"""

from __future__ import annotations

import torch

from gcrl_hpo.agents.awr import actor_mean, actor_specs, gaussian_log_prob
from gcrl_hpo.agents.base import Agent, Batch, NoValueError, Params


class GCBC(Agent):
    name = "gcbc"
    has_value = False
    uses_temperature = False

    def specs(self) -> list:
        return actor_specs(self.obs_dim, self.action_dim, self.config.actor_hidden)

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        obs, goals, actions = batch["observations"], batch["actor_goals"], batch["actions"]
        mean = actor_mean(params, obs, goals, len(self.config.actor_hidden), self.compute_dtype)
        log_prob = gaussian_log_prob(mean, actions)  # [M, B]
        loss = -log_prob.mean(dim=1)
        info = {
            "actor/loss": loss.detach(),
            "actor/log_prob": log_prob.detach().mean(dim=1),
            "actor/mse": ((mean.detach() - actions) ** 2).mean(dim=(1, 2)),
        }
        return loss, info

    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        raise NoValueError("GCBC learns no value: it has no advantage (the AWR diagnostics do not apply to it)")

    def goal_score(self, params, observations, goals) -> torch.Tensor:
        raise NoValueError("GCBC learns no value: it scores no goals (the value diagnostics do not apply to it)")
