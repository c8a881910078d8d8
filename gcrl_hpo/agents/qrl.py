"""QRL: quasimetric RL with an interval quasimetric embedding (IQE) value and an AWR or a DDPG+BC actor (spec §3, §9).

Networks: one encoder φ = MLP(value_hidden, latent) with LayerNorm on hidden layers, **shared by states and goals**;
the IQE mixing logit p (α_m = sigmoid(p), init 0); the dual variable λ = exp(ℓ) (init ℓ = 0); the actor; for the
DDPG+BC actor only, the latent dynamics model f = MLP(value_hidden, latent) with LayerNorm on hidden layers, on
``[φ(s), a]`` (group ``dynamics``, last in the layout, so the other groups' offsets and initial values are the same
for both extractors). No target network.

IQE (spec §3, :mod:`gcrl_hpo.agents.iqe`): split φ(s), φ(g) ∈ R^latent into K = latent / 8 components of 8. For
component k with x = φ(s)_k and y = φ(g)_k, ``d_k`` is the Lebesgue length of ``∪_{j: x_j < y_j} [x_j, y_j]``, and
``d(s, g) = α_m · mean_k d_k + (1 − α_m) · max_k d_k``.

Value loss with ``d⁻ = d(s, g_v)`` (random goals) and ``d⁺ = d(s, s')``:
``L_neg = mean(100 · softplus(5 − d⁻ / 100))``, ``L_pos = mean(relu(d⁺ − 1)²)``, ``L_val = L_neg + sg(λ) · L_pos``;
dual loss ``L_λ = λ · (ε − sg(L_pos))`` with ε = ``dual_margin``. Total ``L_val + L_λ + L_π`` (AWR) or
``L_val + L_λ + L_dyn + L_π`` (DDPG+BC).

Dynamics loss (DDPG+BC only; gradients reach f, φ and p): ``z = φ(s)``, ``z' = φ(s')``, ``ẑ' = z + f([z, a])``,
``L_dyn = ½ · mean(d_IQE(z', ẑ') + d_IQE(ẑ', z'))`` with the IQE applied to the latents directly.

Actor (``config.extractor``): AWR (paper) with ``A = d(s, g_π) − d(s', g_π)``, the one-step reduction of the distance
to the goal; or DDPG+BC (OGBench's default, :mod:`gcrl_hpo.agents.ddpgbc`): with φ, p and f frozen,
``z = φ(s)``, ``z_g = φ(g_π)``, ``ẑ' = z + f([z, â])`` and ``Q̂ = −d_IQE(ẑ', z_g)``, minus the predicted distance left
after taking â. :meth:`QRL.advantage` (``d(s, g) − d(s', g)``) and :meth:`QRL.goal_score` (``−d(s, g)``) are the same
for both extractors: they need only φ and p, which both train.

Precision (bfloat16; every input layer is float32, see :mod:`gcrl_hpo.agents.precision`): φ's hidden layers and the
actor's run in bfloat16; φ's output layer (the latent) is float32, and so is all of the IQE — the sort of the interval
starts, the union lengths, the mean/max mix — as well as the softplus and ReLU² terms, λ and the dual loss. The latent
must be float32: distances grow to hundreds of steps, where bfloat16's spacing (1 to 2) is larger than the one-step
distance reduction the advantage measures. The dynamics model f runs its hidden layers in bfloat16 too, with a float32
output layer, so ẑ' = z + f(·) is a float32 latent and the dynamics loss and ``Q̂`` are float32 IQE distances.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gcrl_hpo.agents.awr import actor_specs, awr_actor_loss
from gcrl_hpo.agents.base import Agent, AgentConfig, Batch, Params
from gcrl_hpo.agents.ddpgbc import ddpgbc_actor_loss, frozen
from gcrl_hpo.agents.iqe import DIM_PER_COMPONENT, iqe_distance
from gcrl_hpo.agents.nn import mlp, mlp_specs
from gcrl_hpo.agents.params import ParamSpec

PHI = "value/phi"
ALPHA_LOGIT = "value/iqe/alpha_logit"
LOG_LAMBDA = "dual/lambda/log"
DYNAMICS = "dynamics/f"


class QRL(Agent):
    name = "qrl"
    target_group = None

    def __init__(self, config: AgentConfig, obs_dim: int, action_dim: int):
        if config.latent_dim % DIM_PER_COMPONENT:
            raise ValueError(
                f"QRL latent_dim={config.latent_dim} must be a multiple of {DIM_PER_COMPONENT} (IQE component size)"
            )
        super().__init__(config, obs_dim, action_dim)

    def specs(self) -> list:
        cfg = self.config
        value = [
            *mlp_specs(PHI, self.obs_dim, (*cfg.value_hidden, cfg.latent_dim), cfg.layer_norm),
            ParamSpec(ALPHA_LOGIT, (1,), init="zeros"),
        ]
        dual = [ParamSpec(LOG_LAMBDA, (1,), init="zeros")]
        specs = [*value, *dual, *actor_specs(self.obs_dim, self.action_dim, cfg.actor_hidden)]
        if cfg.extractor == "ddpgbc":
            dims = (*cfg.value_hidden, cfg.latent_dim)
            specs += mlp_specs(DYNAMICS, cfg.latent_dim + self.action_dim, dims, cfg.layer_norm)
        return specs

    def phi(self, params: Params, states: torch.Tensor) -> torch.Tensor:
        """φ(s) ``[M, N, obs]`` → ``[M, N, latent]`` (states and goals share φ)."""
        return mlp(
            params, PHI, states, len(self.config.value_hidden) + 1, self.config.layer_norm, dtype=self.compute_dtype
        )

    def predict_next_latent(self, params: Params, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """ẑ' = z + f([z, a]) ``[M, N, latent]`` (float32: f's output layer is float32)."""
        x = torch.cat([latents, actions], dim=-1)
        depth = len(self.config.value_hidden) + 1
        return latents + mlp(params, DYNAMICS, x, depth, self.config.layer_norm, dtype=self.compute_dtype)

    def distance(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """d(s, g) ``[M, B]`` (one φ pass over ``[s; g]``)."""
        batch_size = observations.shape[1]
        z = self.phi(params, torch.cat([observations, goals], 1))
        return iqe_distance(z[:, :batch_size], z[:, batch_size:], params[ALPHA_LOGIT])

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        obs, next_obs, goals = batch["observations"], batch["next_observations"], batch["value_goals"]
        b = obs.shape[1]
        z = self.phi(params, torch.cat([obs, next_obs, goals], 1))  # [M, 3B, latent]
        z_obs, z_next, z_goal = z[:, :b], z[:, b : 2 * b], z[:, 2 * b :]
        value_loss, dual_loss, info = self._value_losses(params, z_obs, z_next, z_goal, hyper)
        if self.config.extractor == "awr":
            actor_loss, actor_info = self._awr_actor_loss(params, batch, z_obs, z_next, temperature, hyper)
            total = value_loss + dual_loss + actor_loss
        else:
            dynamics_loss = self._dynamics_loss(params, z_obs, z_next, batch["actions"])
            actor_loss, actor_info = self._ddpgbc_actor_loss(params, batch, z_obs, temperature)
            info["dynamics/loss"] = dynamics_loss.detach()
            total = value_loss + dual_loss + dynamics_loss + actor_loss
        info["actor/loss"] = actor_loss.detach()
        info.update(actor_info)
        return total, info

    def _value_losses(self, params: Params, z_obs, z_next, z_goal, hyper) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """``L_val`` and ``L_λ`` ``[M]`` from the latents of s, s' and g_v, and their logged values."""
        b = z_obs.shape[1]
        alpha_logit = params[ALPHA_LOGIT]
        d = iqe_distance(torch.cat([z_obs, z_obs], 1), torch.cat([z_goal, z_next], 1), alpha_logit)
        d_neg, d_pos = d[:, :b], d[:, b:]  # d(s, g_v), d(s, s')  [M, B]
        neg_loss = (100.0 * F.softplus(5.0 - d_neg / 100.0)).mean(dim=1)
        pos_loss = F.relu(d_pos - 1.0).square().mean(dim=1)
        lam = params[LOG_LAMBDA][:, 0].exp()  # [M]
        value_loss = neg_loss + lam.detach() * pos_loss
        dual_margin = self.member_value("dual_margin", hyper)  # float, or [M, 1] per member
        if isinstance(dual_margin, torch.Tensor):
            dual_margin = dual_margin[:, 0]
        dual_loss = lam * (dual_margin - pos_loss.detach())
        info = {
            "value/loss": value_loss.detach(),
            "value/d_neg_loss": neg_loss.detach(),
            "value/d_pos_loss": pos_loss.detach(),
            "value/d_neg_mean": d_neg.detach().mean(dim=1),
            "value/d_pos_mean": d_pos.detach().mean(dim=1),
            "value/alpha": torch.sigmoid(alpha_logit.detach()[:, 0]),
            "dual/loss": dual_loss.detach(),
            "dual/lambda": lam.detach(),
        }
        return value_loss, dual_loss, info

    def _awr_actor_loss(self, params: Params, batch: Batch, z_obs, z_next, temperature, hyper):
        """AWR with ``A = d(s, g_π) − d(s', g_π)``, reusing φ(s) and φ(s') of the value pass."""
        b = z_obs.shape[1]
        with torch.no_grad():
            z_actor_goal = self.phi(params, batch["actor_goals"])
            d_actor = iqe_distance(
                torch.cat([z_obs, z_next], 1), torch.cat([z_actor_goal, z_actor_goal], 1), params[ALPHA_LOGIT]
            )
            advantages = d_actor[:, :b] - d_actor[:, b:]
        return awr_actor_loss(
            params,
            batch["observations"],
            batch["actor_goals"],
            batch["actions"],
            advantages,
            temperature,
            len(self.config.actor_hidden),
            self.member_value("w_max", hyper),
            self.compute_dtype,
        )

    def _dynamics_loss(self, params: Params, z_obs, z_next, actions) -> torch.Tensor:
        """``L_dyn`` ``[M]`` (trains f, φ and p): z, z' of the value pass, ẑ' = z + f([z, a])."""
        b = z_obs.shape[1]
        z_pred = self.predict_next_latent(params, z_obs, actions)
        d_dyn = iqe_distance(torch.cat([z_next, z_pred], 1), torch.cat([z_pred, z_next], 1), params[ALPHA_LOGIT])
        return 0.5 * (d_dyn[:, :b] + d_dyn[:, b:]).mean(dim=1)

    def _ddpgbc_actor_loss(self, params: Params, batch: Batch, z_obs, temperature):
        """DDPG+BC with ``Q̂ = −d(z + f([z, â]), φ(g_π))``: φ, p and f frozen, only â carries a gradient."""
        model = frozen(params)
        z_frozen = z_obs.detach()
        with torch.no_grad():
            z_actor_goal = self.phi(model, batch["actor_goals"])  # z_g = φ(g_π)

        def q_of_action(pi_actions: torch.Tensor) -> torch.Tensor:  # Q̂ = −d(z + f([z, â]), z_g)
            z_next_pi = self.predict_next_latent(model, z_frozen, pi_actions)
            return -iqe_distance(z_next_pi, z_actor_goal, model[ALPHA_LOGIT])

        return ddpgbc_actor_loss(
            params,
            batch["observations"],
            batch["actor_goals"],
            batch["actions"],
            q_of_action,
            temperature,
            len(self.config.actor_hidden),
            self.compute_dtype,
        )

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        """``d(s, g) − d(s', g)`` ``[M, B]``, for either extractor."""
        batch_size = observations.shape[1]
        z = self.phi(params, torch.cat([observations, next_observations, goals], 1))
        z_goal = z[:, 2 * batch_size :]
        d = iqe_distance(z[:, : 2 * batch_size], torch.cat([z_goal, z_goal], 1), params[ALPHA_LOGIT])
        return d[:, :batch_size] - d[:, batch_size:]

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        """``−d(s, g)`` ``[M, B]``, for either extractor."""
        return -self.distance(params, observations, goals)
