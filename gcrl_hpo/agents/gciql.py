"""GCIQL: goal-conditioned implicit Q-learning with an AWR or a DDPG+BC actor (spec §1, §9).

Networks: an ensemble of two Q(s, g, a) MLPs on ``[s, g, a]`` with LayerNorm and its target copy Q̄ (EMA, τ); a single
V(s, g) MLP on ``[s, g]`` with LayerNorm; the actor.

Value (expectile κ) loss: ``Q̄ = min(Q̄₁, Q̄₂)(s, g_v, a)``, ``u = Q̄ − V(s, g_v)``,
``L_V = mean(|κ − 1(u < 0)| · u²)``.
Critic loss: ``y = r + γ · m · V(s', g_v)`` (online V, no gradient), ``L_Q = mean((Q₁ − y)² + (Q₂ − y)²)``.

Actor (``config.extractor``): AWR (paper) with ``A = min(Q₁, Q₂)(s, g_π, a) − V(s, g_π)`` on the online networks;
or DDPG+BC (OGBench's default, :mod:`gcrl_hpo.agents.ddpgbc`) with ``Q̂ = min(Q₁, Q₂)(s, g_π, â)``, the online critic
with frozen parameters. The networks are the same for both. Total ``L_V + L_Q + L_π``; the EMA target covers the
critic only.

:meth:`GCIQL.advantage` is ``min(Q₁, Q₂)(s, g, a) − V(s, g)`` for both extractors: with DDPG+BC, V is still trained
(it is the critic's target), so the same advantage still ranks goals, though no actor weighs samples by it.

Precision (bfloat16; every input and output layer is float32, see :mod:`gcrl_hpo.agents.precision`): Q (online and
target), V and the actor run their hidden layers in bfloat16, and the AWR advantage ``min Q(s, g, a) − V(s, g)`` is
read from those same passes. Every network's output layer is float32, so Q, V, y, the expectile weights, the advantage
and DDPG+BC's ``Q̂`` are float32 numbers, as are the losses and their means.

The advantage is the small action-dependent part of Q (~1/500 of |Q| ≈ 50…100) minus another network's output, so
bfloat16's rounding (2⁻⁹ of |Q| per hidden activation) is of its size. For that reason the critic ran in float32 until
2026-12-18 (numerics revision 1, :mod:`gcrl_hpo.landscape.numerics`). Measured since on pointmaze-medium (15,000 steps,
README "Precision"), the bfloat16 critic learns like float32 within seed noise:

* 8 seeds at η 3e-4: final distance Δ −1.38 ± 1.08 (permutation p 0.22), success Δ +0.043 (p 0.26);
* 8 seeds at η 1e-3, where float32 learns (success 0.142, distance 14.05): every check of the issue passes, on all 8
  seeds and on each 4-seed block (Δ success +0.003 ± 0.068, Δ distance +0.13 ± 1.77, permutation p 1.00 / 0.94);
* float32 against itself (two disjoint 4-seed groups of its 8 seeds) differs by more than the issue's 1.0 in final
  distance in 29 % (η 3e-4) and 63 % (η 1e-3) of the splits, by up to 2.06 and 3.72; an earlier 4-seed study on
  another machine's dataset, where the bfloat16 critic ended 2.1–2.9 farther than float32, lies within that spread.

A float32 critic cost GCIQL most of bfloat16's speed: on AMX, 1.29× / 1.78× the JAX reference (eager / compiled),
against 1.66× / 2.85× with the critic in bfloat16 and only the advantage's passes in float32.
"""

from __future__ import annotations

import torch

from gcrl_hpo.agents.awr import actor_specs, awr_actor_loss
from gcrl_hpo.agents.base import Agent, Batch, Params
from gcrl_hpo.agents.ddpgbc import ddpgbc_actor_loss, frozen
from gcrl_hpo.agents.gcivl import expectile_weight
from gcrl_hpo.agents.nn import mlp, mlp_specs

CRITIC = "critic/q"
VALUE = "value/v"


class GCIQL(Agent):
    name = "gciql"
    target_group = "critic"

    def specs(self) -> list:
        cfg = self.config
        dims = (*cfg.value_hidden, 1)
        critic = mlp_specs(CRITIC, 2 * self.obs_dim + self.action_dim, dims, cfg.layer_norm, ensemble=2)
        value = mlp_specs(VALUE, 2 * self.obs_dim, dims, cfg.layer_norm)
        return [*critic, *value, *actor_specs(self.obs_dim, self.action_dim, cfg.actor_hidden)]

    def critic(
        self, params: Params, observations: torch.Tensor, goals: torch.Tensor, actions: torch.Tensor
    ) -> torch.Tensor:
        """Both heads ``[M, 2, B]`` of Q(s, g, a) (``params`` may be the online or the target views)."""
        x = torch.cat([observations, goals, actions], dim=-1)
        num_layers = len(self.config.value_hidden) + 1
        return mlp(params, CRITIC, x, num_layers, self.config.layer_norm, 2, dtype=self.compute_dtype)[..., 0]

    def value(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """V(s, g) ``[M, B]``."""
        x = torch.cat([observations, goals], dim=-1)
        return mlp(
            params, VALUE, x, len(self.config.value_hidden) + 1, self.config.layer_norm, dtype=self.compute_dtype
        )[..., 0]

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        value_loss, critic_loss, v, q, v_actor = self._value_and_critic_losses(params, target, batch, hyper)
        actor_loss, actor_info = self._actor_loss(params, batch, v_actor, temperature, hyper)
        info = {
            "value/loss": value_loss.detach(),
            "value/v_mean": v.detach().mean(dim=1),
            "critic/loss": critic_loss.detach(),
            "critic/q_mean": q.detach().mean(dim=(1, 2)),
            "actor/loss": actor_loss.detach(),
        }
        info.update(actor_info)
        return value_loss + critic_loss + actor_loss, info

    def _value_and_critic_losses(self, params: Params, target: Params, batch: Batch, hyper):
        """``(L_V, L_Q, V(s, g_v), Q_e(s, g_v, a), V(s, g_π))``; the last only for the AWR actor (else ``None``),
        computed in the same pass as V(s', g_v)."""
        discount = self.member_value("discount", hyper)  # float, or [M, 1] per member
        obs, next_obs, actions = batch["observations"], batch["next_observations"], batch["actions"]
        goals, actor_goals = batch["value_goals"], batch["actor_goals"]
        batch_size = obs.shape[1]
        v_actor = None
        with torch.no_grad():
            target_q = self.critic(target, obs, goals, actions).min(dim=1).values  # Q̄(s, g_v, a)  [M, B]
            if self.config.extractor == "awr":  # one pass over both
                v_rest = self.value(params, torch.cat([next_obs, obs], 1), torch.cat([goals, actor_goals], 1))
                next_v, v_actor = v_rest[:, :batch_size], v_rest[:, batch_size:]  # V(s', g_v), V(s, g_π)
            else:
                next_v = self.value(params, next_obs, goals)  # V(s', g_v)
            q_target = batch["rewards"] + discount * batch["masks"] * next_v  # y  [M, B]
        v = self.value(params, obs, goals)
        diff = target_q - v
        value_loss = (expectile_weight(diff.detach(), self.member_value("expectile", hyper)) * diff.square()).mean(
            dim=1
        )
        q = self.critic(params, obs, goals, actions)  # [M, 2, B]
        critic_loss = (q - q_target.unsqueeze(1)).square().mean(dim=2).sum(dim=1)
        return value_loss, critic_loss, v, q, v_actor

    def _actor_loss(self, params: Params, batch: Batch, v_actor, temperature, hyper):
        """AWR with ``A = min_e Q_e(s, g_π, a) − V(s, g_π)``, or DDPG+BC through the frozen critic."""
        obs, actions, actor_goals = batch["observations"], batch["actions"], batch["actor_goals"]
        num_hidden = len(self.config.actor_hidden)
        if self.config.extractor == "awr":
            with torch.no_grad():
                advantages = self.critic(params, obs, actor_goals, actions).min(dim=1).values - v_actor
            return awr_actor_loss(
                params,
                obs,
                actor_goals,
                actions,
                advantages,
                temperature,
                num_hidden,
                self.member_value("w_max", hyper),
                self.compute_dtype,
            )
        critic_params = frozen(params)
        return ddpgbc_actor_loss(
            params,
            obs,
            actor_goals,
            actions,
            lambda pi_actions: self.critic(critic_params, obs, actor_goals, pi_actions).min(dim=1).values,
            temperature,
            num_hidden,
            self.compute_dtype,
        )

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        """``min(Q₁, Q₂)(s, g, a) − V(s, g)`` ``[M, B]`` (online networks), for either extractor."""
        q = self.critic(params, observations, goals, actions).min(dim=1).values
        return q - self.value(params, observations, goals)

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        """V(s, g) ``[M, B]``, for either extractor."""
        return self.value(params, observations, goals)
