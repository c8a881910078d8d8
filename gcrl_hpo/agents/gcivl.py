"""GCIVL: goal-conditioned implicit V-learning (value-only IQL) with an AWR actor (spec §2, §9).

Networks: an ensemble of two V(s, g) MLPs with LayerNorm, a target copy V̄ (EMA, τ), and the actor.

Value loss (expectile κ): ``y = r + γ·m·min(V̄₁, V̄₂)(s', g)``, ``A_w = y − ½(V̄₁ + V̄₂)(s, g)`` (only weights),
``y_i = r + γ·m·V̄_i(s', g)``, ``L_V = Σ_i mean(|κ − 1(A_w < 0)| · (y_i − V_i(s, g))²)``.

Advantage (paper Table "advantage signals"): ``A = V(s', g) − V(s, g)`` with V = ½(V₁ + V₂) online — one-step value
progress, no reward and no γ.

AWR only (``config.extractor = "awr"``): GCIVL learns no Q function, so DDPG+BC has no critic to climb (OGBench's
GCIVL is AWR-only as well); constructing it with ``extractor = "ddpgbc"`` raises a ``ValueError``.

Precision (bfloat16; every input layer is float32, see :mod:`gcrl_hpo.agents.precision`): the hidden layers of V, V̄ and
the actor run in bfloat16; the value heads' output layer is float32, so V, the targets ``y``, the expectile weights (a
sign test of ``y − V̄``) and the advantage — a difference of two values near −100 whose size is about one — are float32
numbers, as are the losses and their means.
"""

from __future__ import annotations

import torch

from gcrl_hpo.agents.awr import actor_specs, awr_actor_loss
from gcrl_hpo.agents.base import Agent, AgentConfig, Batch, Params
from gcrl_hpo.agents.nn import mlp, mlp_specs

VALUE = "value/v"


def expectile_weight(advantage: torch.Tensor, expectile: float | torch.Tensor) -> torch.Tensor:
    """``|κ − 1(A < 0)|``: κ where A ≥ 0, 1 − κ where A < 0 (κ a float, or a tensor broadcasting against A, e.g.
    ``[M, 1]`` per member)."""
    return torch.where(advantage >= 0, expectile, 1.0 - expectile)


class GCIVL(Agent):
    name = "gcivl"
    target_group = "value"

    def __init__(self, config: AgentConfig, obs_dim: int, action_dim: int):
        if config.extractor != "awr":
            raise ValueError(
                f"GCIVL supports only AWR policy extraction (extractor='awr'), got extractor={config.extractor!r}: "
                "it learns no Q function for DDPG+BC to climb (OGBench's GCIVL is AWR-only)"
            )
        super().__init__(config, obs_dim, action_dim)

    def specs(self) -> list:
        value = mlp_specs(VALUE, 2 * self.obs_dim, (*self.config.value_hidden, 1), self.config.layer_norm, ensemble=2)
        return [*value, *actor_specs(self.obs_dim, self.action_dim, self.config.actor_hidden)]

    def value(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Both heads ``[M, 2, B]`` of V(s, g)."""
        x = torch.cat([observations, goals], dim=-1)
        return mlp(
            params, VALUE, x, len(self.config.value_hidden) + 1, self.config.layer_norm, 2, dtype=self.compute_dtype
        )[..., 0]

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        cfg = self.config
        discount = self.member_value("discount", hyper)  # float, or [M, 1] per member
        discount_heads = discount.unsqueeze(1) if isinstance(discount, torch.Tensor) else discount  # [M, 1, 1]
        obs, next_obs, goals = batch["observations"], batch["next_observations"], batch["value_goals"]
        rewards, masks = batch["rewards"].unsqueeze(1), batch["masks"].unsqueeze(1)  # [M, 1, B]
        batch_size = obs.shape[1]
        with torch.no_grad():
            target_v = self.value(target, torch.cat([next_obs, obs], 1), torch.cat([goals, goals], 1))
            next_v_t, v_t = target_v[..., :batch_size], target_v[..., batch_size:]  # [M, 2, B]
            q = rewards[:, 0] + discount * masks[:, 0] * next_v_t.min(dim=1).values  # [M, B]
            expectile = self.member_value("expectile", hyper)
            weight = expectile_weight(q - v_t.mean(dim=1), expectile).unsqueeze(1)  # [M, 1, B]
            q_heads = rewards + discount_heads * masks * next_v_t  # [M, 2, B]
        v = self.value(params, obs, goals)
        value_loss = (weight * (q_heads - v) ** 2).mean(dim=2).sum(dim=1)  # [M]

        advantages = self.advantage(params, obs, batch["actions"], next_obs, batch["actor_goals"])
        actor_loss, actor_info = awr_actor_loss(
            params,
            obs,
            batch["actor_goals"],
            batch["actions"],
            advantages,
            temperature,
            len(cfg.actor_hidden),
            self.member_value("w_max", hyper),
            self.compute_dtype,
        )
        info = {
            "value/loss": value_loss.detach(),
            "value/v_mean": v.detach().mean(dim=(1, 2)),
            "actor/loss": actor_loss.detach(),
        }
        info.update(actor_info)
        return value_loss + actor_loss, info

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        batch_size = observations.shape[1]
        v = self.value(params, torch.cat([next_observations, observations], 1), torch.cat([goals, goals], 1))
        v = v.detach().mean(dim=1)
        return v[:, :batch_size] - v[:, batch_size:]

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        return self.value(params, observations, goals).detach().mean(dim=1)
