"""CRL: contrastive RL with an AWR or a DDPG+BC actor (spec §4, §9).

Networks: the critic, an ensemble of two bilinear nets ``Q_e(s, a, g) = φ_e(s, a) · ψ_e(g) / √d`` (φ_e on ``[s, a]``,
ψ_e on ``g``, each MLP(value_hidden, d) with LayerNorm on hidden layers, d = ``latent_dim``); for the AWR actor only, a
separate non-ensemble bilinear ``V(s, g) = φ_V(s) · ψ_V(g) / √d`` (group ``value``); the actor. No target networks.

Contrastive loss (sigmoid BCE, in-batch negatives): logits ``L^e_ij = φ_e(s_i, a_i) · ψ_e(g_v,j) / √d`` (B × B per
member and head), labels the identity, ``L_Q = mean_{i, j, e} [softplus(L^e_ij) − 1(i = j) · L^e_ij]``; V the same on
``(s, g_v)``. Total ``L_Q + L_V + L_π`` (AWR) or ``L_Q + L_π`` (DDPG+BC, no V net and no ``L_V``).

Actor (``config.extractor``):

* AWR (paper; spec §4): ``A = min(Q₁, Q₂)(s, a, g) − V(s, g)`` on the raw logits. OGBench versions before its commit
  "Improve the stability of CRL" (2025-06) exponentiated the bilinear outputs and took ``log(max(·, 1e-6))`` of them
  in the actor, i.e. floored both logits at ``log 1e-6 ≈ −13.8``; current OGBench uses the logits as they are, and so
  does this module.
* DDPG+BC (OGBench's default, :mod:`gcrl_hpo.agents.ddpgbc`): ``Q̂ = min(Q₁, Q₂)(s, â, g_π)``, the bilinear logits of
  the frozen critic.

Without V (DDPG+BC) the diagnostics' scores are the critic's: :meth:`CRL.advantage` is the logit
``min_e Q_e(s, a, g)`` — not an advantage (no baseline is subtracted) but the score DDPG+BC climbs, so goals can still
be ranked by it while the AWR-only diagnostics (weights exp(α·A)) do not apply; :meth:`CRL.goal_score` is
``min_e Q_e(s, clip(μ(s, g), −1, 1), g)``, the critic's value of the policy's own action (V^π(s, g)).

Precision (bfloat16): all four encoders run in bfloat16 after their float32 input layer
(:mod:`gcrl_hpo.agents.precision`), including their output layer, and so does the in-batch logit product; the logits are
turned into float32 before the softplus, the diagonal term and the means. The latents may be bfloat16 because a logit is
a dot product accumulated in float32 of 512 terms each rounded to 2⁻⁹ relative error: the error of the sum is far below
the logits' spread. The advantage's bilinear scores ``φ · ψ``, DDPG+BC's ``Q̂`` and the goal scores are summed in
float32 from the bfloat16 latents.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from gcrl_hpo.agents.awr import actor_specs, awr_actor_loss
from gcrl_hpo.agents.base import Agent, Batch, Params
from gcrl_hpo.agents.ddpgbc import ddpgbc_actor_loss, frozen
from gcrl_hpo.agents.nn import mlp, mlp_specs, widen

CRITIC_PHI = "critic/phi"
CRITIC_PSI = "critic/psi"
VALUE_PHI = "value/phi"
VALUE_PSI = "value/psi"


def contrastive_loss(phi: torch.Tensor, psi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sigmoid BCE of the in-batch logit matrix against identity labels.

    Args:
        phi: ``[N, B, d]`` representations of (s, a) or s; ``psi``: ``[N, B, d]`` of the goals (N = members × heads).
    Returns:
        the loss ``[N]`` (mean over the B × B entries) and the logits ``[N, B, B]``.
    """
    logits = widen(torch.bmm(phi, psi.transpose(1, 2))) / math.sqrt(phi.shape[-1])
    batch_size = logits.shape[-1]
    # BCE with logits: softplus(L) − y·L, labels y = 1 on the diagonal only.
    loss = F.softplus(logits).mean(dim=(1, 2)) - logits.diagonal(dim1=1, dim2=2).sum(dim=1) / batch_size**2
    return loss, logits


def _logit_stats(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean diagonal (positive) and off-diagonal (negative) logit of ``[..., B, B]`` → ``[...]`` each."""
    batch_size = logits.shape[-1]
    diagonal = logits.diagonal(dim1=-2, dim2=-1).sum(-1)
    return diagonal / batch_size, (logits.sum(dim=(-2, -1)) - diagonal) / (batch_size * (batch_size - 1))


class CRL(Agent):
    name = "crl"
    target_group = None

    def specs(self) -> list:
        cfg = self.config
        dims = (*cfg.value_hidden, cfg.latent_dim)
        critic = [
            *mlp_specs(CRITIC_PHI, self.obs_dim + self.action_dim, dims, cfg.layer_norm, ensemble=2),
            *mlp_specs(CRITIC_PSI, self.obs_dim, dims, cfg.layer_norm, ensemble=2),
        ]
        value = [  # V exists only as the AWR baseline
            *mlp_specs(VALUE_PHI, self.obs_dim, dims, cfg.layer_norm),
            *mlp_specs(VALUE_PSI, self.obs_dim, dims, cfg.layer_norm),
        ]
        if cfg.extractor != "awr":
            value = []
        return [*critic, *value, *actor_specs(self.obs_dim, self.action_dim, cfg.actor_hidden)]

    def _net(self, params: Params, prefix: str, x: torch.Tensor, ensemble: int = 0) -> torch.Tensor:
        dtype = self.compute_dtype
        depth = len(self.config.value_hidden) + 1
        return mlp(params, prefix, x, depth, self.config.layer_norm, ensemble, dtype=dtype, output_dtype=dtype)

    def critic_phi(self, params: Params, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """φ_e(s, a) ``[M, 2, B, d]``."""
        return self._net(params, CRITIC_PHI, torch.cat([observations, actions], dim=-1), ensemble=2)

    def critic_psi(self, params: Params, goals: torch.Tensor) -> torch.Tensor:
        """ψ_e(g) ``[M, 2, B, d]``."""
        return self._net(params, CRITIC_PSI, goals, ensemble=2)

    def value_phi(self, params: Params, observations: torch.Tensor) -> torch.Tensor:
        """φ_V(s) ``[M, B, d]``."""
        return self._net(params, VALUE_PHI, observations)

    def value_psi(self, params: Params, goals: torch.Tensor) -> torch.Tensor:
        """ψ_V(g) ``[M, B, d]``."""
        return self._net(params, VALUE_PSI, goals)

    def _q(self, critic_phi: torch.Tensor, critic_psi: torch.Tensor) -> torch.Tensor:
        """``min_e φ_e · ψ_e / √d`` ``[M, B]`` in float32 from φ_e, ψ_e ``[M, 2, B, d]``."""
        scale = 1.0 / math.sqrt(self.config.latent_dim)
        return (widen(critic_phi) * widen(critic_psi)).sum(-1).min(dim=1).values * scale

    def _advantage(
        self, critic_phi: torch.Tensor, value_phi: torch.Tensor, params: Params, goals: torch.Tensor
    ) -> torch.Tensor:
        """``A = min_e Q_e − V`` ``[M, B]`` on the raw logits (no floor).

        Args:
            critic_phi: φ_e(s, a) ``[M, 2, B, d]``; value_phi: φ_V(s) ``[M, B, d]``; goals: g ``[M, B, obs]``.
        """
        scale = 1.0 / math.sqrt(self.config.latent_dim)
        v = (widen(value_phi) * widen(self.value_psi(params, goals))).sum(-1) * scale
        return self._q(critic_phi, self.critic_psi(params, goals)) - v

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        critic_loss, critic_phi, info = self._critic_loss(params, batch)
        if self.config.extractor == "awr":
            value_loss, actor_loss, actor_info, value_info = self._awr_losses(
                params, batch, critic_phi, temperature, hyper
            )
            info.update(value_info)
            total = critic_loss + value_loss + actor_loss
        else:
            actor_loss, actor_info = self._ddpgbc_actor_loss(params, batch, temperature)
            total = critic_loss + actor_loss
        info["actor/loss"] = actor_loss.detach()
        info.update(actor_info)
        return total, info

    def _critic_loss(self, params: Params, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """The ensemble's mean contrastive loss ``[M]``, φ_e(s, a) ``[M, 2, B, d]`` and the logged critic values."""
        obs = batch["observations"]
        members, batch_size = obs.shape[:2]
        d = self.config.latent_dim
        critic_phi = self.critic_phi(params, obs, batch["actions"])  # [M, 2, B, d]
        critic_psi = self.critic_psi(params, batch["value_goals"])
        critic_loss, critic_logits = contrastive_loss(
            critic_phi.reshape(2 * members, batch_size, d), critic_psi.reshape(2 * members, batch_size, d)
        )
        critic_loss = critic_loss.view(members, 2).mean(dim=1)
        with torch.no_grad():
            critic_pos, critic_neg = _logit_stats(critic_logits.view(members, 2, batch_size, batch_size).mean(1))
        info = {"critic/loss": critic_loss.detach(), "critic/logits_pos": critic_pos, "critic/logits_neg": critic_neg}
        return critic_loss, critic_phi, info

    def _awr_losses(self, params: Params, batch: Batch, critic_phi, temperature, hyper):
        """The value's contrastive loss and the AWR actor's, reusing φ_e(s, a) and φ_V(s) for the advantages:
        ``(value loss, actor loss, actor info, value info)``."""
        obs, actor_goals = batch["observations"], batch["actor_goals"]
        value_phi = self.value_phi(params, obs)  # [M, B, d]
        value_loss, value_logits = contrastive_loss(value_phi, self.value_psi(params, batch["value_goals"]))
        with torch.no_grad():
            advantages = self._advantage(critic_phi, value_phi, params, actor_goals)
            value_pos, value_neg = _logit_stats(value_logits)
        actor_loss, actor_info = awr_actor_loss(
            params,
            obs,
            actor_goals,
            batch["actions"],
            advantages,
            temperature,
            len(self.config.actor_hidden),
            self.member_value("w_max", hyper),
            self.compute_dtype,
        )
        value_info = {"value/loss": value_loss.detach(), "value/logits_pos": value_pos, "value/logits_neg": value_neg}
        return value_loss, actor_loss, actor_info, value_info

    def _ddpgbc_actor_loss(self, params: Params, batch: Batch, temperature):
        """DDPG+BC with the frozen critic's ``Q(s, â, g_π)``."""
        obs, actor_goals = batch["observations"], batch["actor_goals"]
        critic_params = frozen(params)
        with torch.no_grad():
            actor_psi = self.critic_psi(critic_params, actor_goals)  # ψ_e(g_π)  [M, 2, B, d]
        return ddpgbc_actor_loss(
            params,
            obs,
            actor_goals,
            batch["actions"],
            lambda pi_actions: self._q(self.critic_phi(critic_params, obs, pi_actions), actor_psi),
            temperature,
            len(self.config.actor_hidden),
            self.compute_dtype,
        )

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        """AWR: ``min_e Q_e(s, a, g) − V(s, g)`` ``[M, B]``. DDPG+BC (no V): the critic logit ``min_e Q_e(s, a, g)``,
        not an advantage but the score DDPG+BC climbs (the AWR-only diagnostics do not apply to it)."""
        critic_phi = self.critic_phi(params, observations, actions)
        if self.config.extractor != "awr":
            return self._q(critic_phi, self.critic_psi(params, goals))
        return self._advantage(critic_phi, self.value_phi(params, observations), params, goals)

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        """AWR: the V logit ``φ_V(s) · ψ_V(g) / √d`` ``[M, B]``. DDPG+BC (no V): ``min_e Q_e(s, â, g)`` with the
        policy's action ``â = clip(μ(s, g), −1, 1)``, the critic's value of the policy (V^π(s, g))."""
        if self.config.extractor != "awr":
            pi_actions = self.actor_mean(params, observations, goals).clamp(-1.0, 1.0)
            return self._q(self.critic_phi(params, observations, pi_actions), self.critic_psi(params, goals))
        v = (widen(self.value_phi(params, observations)) * widen(self.value_psi(params, goals))).sum(-1)
        return v / math.sqrt(self.config.latent_dim)
