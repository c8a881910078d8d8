"""HIQL: hierarchical implicit Q-learning (OGBench ``impls/agents/hiql.py``, ``HGCDataset``), batched over members.

Networks (group ``goal_rep``: φ; group ``value``: V; group ``actor``: both actors):

* the goal representation ``φ([s; g]) = ℓ(MLP([s; g]))``: an MLP with the value net's hidden widths (GELU,
  LayerNorm) to ``rep_dim`` (10), then ``ℓ(z) = z / ‖z‖ · √rep_dim``. One φ, shared by V, its target and both actors
  (OGBench's Flax modules share it); it is trained only through the value loss;
* ``V_e(s, g) = MLP_e([s, φ([s; g])])``, an ensemble of two (LayerNorm), and a target V̄ (EMA of group ``value``,
  the V MLPs alone, τ; the target reads the *online* φ, with no gradient, as OGBench's does);
* the low-level actor ``π_l(a | s, z) = N(μ_l([s, z]), I)`` and the high-level actor ``π_h(z | s, g) = N(μ_h([s, g]),
  I)`` over representations, both Gaussian MLPs with constant σ = 1 (no LayerNorm, mean head × 0.1).

Losses (batch from the sampler's hierarchical goals: ``w`` = ``low_actor_goals`` = ``s_{min(i + k, f(i))}``, ``g_h`` =
``actor_goals`` uniform in the rest of the trajectory, ``t`` = ``high_actor_targets`` = ``s_{min(i + k, j_π)}``):

* value, GCIVL's (expectile κ): ``y = r + γ·m·min_e V̄_e(s', g_v)``, ``A_w = y − ½ Σ_e V̄_e(s, g_v)``,
  ``L_V = Σ_e mean(|κ − 1(A_w < 0)| · (r + γ·m·V̄_e(s', g_v) − V_e(s, g_v))²)``, gradient into V and φ;
* low-level AWR: ``A_l = V(s', w) − V(s, w)`` (V = ½ Σ_e V_e, no gradient), ``L_l = −mean(min(exp(α_l·A_l), w_max) ·
  log π_l(a | s, sg(φ([s; w]))))``;
* high-level AWR: ``A_h = V(t, g_h) − V(s, g_h)``, ``L_h = −mean(min(exp(α_h·A_h), w_max) · log π_h(sg(φ([s; t])) | s,
  g_h))``;
* total ``L_V + L_l + L_h``. Both temperatures are the member's α (OGBench ties them at 3.0) unless the config or the
  member sets ``low_alpha`` (α_l) or ``high_alpha`` (α_h) apart (:meth:`HIQL.level_temperature`); w_max is 100.

Acting (evaluation temperature 0): ``z = ℓ(μ_h([s, g]))``, action ``clip(μ_l([s, z]), −1, 1)``.

Diagnostics: :meth:`HIQL.goal_score` is ``V(s, g)``; :meth:`HIQL.advantage` is the low level's ``V(s', g) − V(s, g)``
and :meth:`HIQL.high_advantage` the high level's ``V(t, g) − V(s, g)`` (both levels' AWR diagnostics:
:mod:`gcrl_hpo.training.level_diagnostics`). The step's logged advantage vector is the low level's; the high level's
scalars are logged as ``high_actor/*``.

Precision (bfloat16): the hidden layers of φ, V, V̄ and both actors run in bfloat16 after their float32 input layer; the
output layers (φ's representation, the values, both means), the normalisation, the log-probabilities, the AWR weights
and the losses stay float32.
"""

from __future__ import annotations

import math

import torch

from gcrl_hpo.agents.awr import awr_weights, gaussian_log_prob
from gcrl_hpo.agents.base import Agent, AgentConfig, Batch, Params
from gcrl_hpo.agents.gcivl import expectile_weight
from gcrl_hpo.agents.nn import linear, linear_spec, mlp, mlp_specs

GOAL_REP = "goal_rep/phi"
VALUE = "value/v"
LOW_ACTOR = "actor/low"
HIGH_ACTOR = "actor/high"


def length_normalise(z: torch.Tensor) -> torch.Tensor:
    """``z / ‖z‖ · √d`` over the last axis (d its size)."""
    return z / torch.linalg.vector_norm(z, dim=-1, keepdim=True) * math.sqrt(z.shape[-1])


class HIQL(Agent):
    name = "hiql"
    target_group = "value"
    hierarchical = True

    def __init__(self, config: AgentConfig, obs_dim: int, action_dim: int):
        if config.extractor != "awr":
            raise ValueError(
                f"HIQL supports only AWR policy extraction (extractor='awr'), got extractor={config.extractor!r}: "
                "both of its actors are AWR actors (as in OGBench)"
            )
        super().__init__(config, obs_dim, action_dim)

    def specs(self) -> list:
        cfg = self.config
        rep, hidden = cfg.rep_dim, cfg.actor_hidden
        return [
            *mlp_specs(GOAL_REP, 2 * self.obs_dim, (*cfg.value_hidden, rep), cfg.layer_norm),
            *mlp_specs(VALUE, self.obs_dim + rep, (*cfg.value_hidden, 1), cfg.layer_norm, ensemble=2),
            *mlp_specs(LOW_ACTOR, self.obs_dim + rep, hidden, layer_norm=False, activate_final=True),
            *linear_spec(f"{LOW_ACTOR}/mean", hidden[-1], self.action_dim, gain=0.1),
            *mlp_specs(HIGH_ACTOR, 2 * self.obs_dim, hidden, layer_norm=False, activate_final=True),
            *linear_spec(f"{HIGH_ACTOR}/mean", hidden[-1], rep, gain=0.1),
        ]

    # ---------------------------------------------------------------- networks

    def goal_rep(self, params: Params, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """``φ([s; g])`` ``[M, B, rep_dim]``, float32."""
        layers = len(self.config.value_hidden) + 1
        z = mlp(
            params, GOAL_REP, torch.cat([states, goals], -1), layers, self.config.layer_norm, dtype=self.compute_dtype
        )
        return length_normalise(z)

    def value_of_rep(self, params: Params, states: torch.Tensor, reps: torch.Tensor) -> torch.Tensor:
        """Both heads ``[M, 2, B]`` of ``V(s, ·)`` given the representations ``reps`` ``[M, B, rep_dim]``."""
        x = torch.cat([states, reps], -1)
        layers = len(self.config.value_hidden) + 1
        return mlp(params, VALUE, x, layers, self.config.layer_norm, 2, dtype=self.compute_dtype)[..., 0]

    def _mean(self, params: Params, prefix: str, x: torch.Tensor) -> torch.Tensor:
        hidden = len(self.config.actor_hidden)
        features = mlp(params, prefix, x, hidden, layer_norm=False, activate_final=True, dtype=self.compute_dtype)
        return linear(params, f"{prefix}/mean", features)

    def low_mean(self, params: Params, states: torch.Tensor, reps: torch.Tensor) -> torch.Tensor:
        """``μ_l([s, z])`` ``[M, B, act]``."""
        return self._mean(params, LOW_ACTOR, torch.cat([states, reps], -1))

    def high_mean(self, params: Params, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """``μ_h([s, g])`` ``[M, B, rep_dim]``."""
        return self._mean(params, HIGH_ACTOR, torch.cat([states, goals], -1))

    def _v(self, params: Params, states: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """``V = ½ Σ_e V_e(s, φ([s; g]))`` ``[M, B]``."""
        return self.value_of_rep(params, states, self.goal_rep(params, states, goals)).mean(dim=1)

    # ---------------------------------------------------------------- losses

    def losses(
        self,
        params: Params,
        target: Params | None,
        batch: Batch,
        temperature: torch.Tensor,
        hyper: dict[str, torch.Tensor] | None = None,
    ):
        value_loss, info = self._value_loss(params, target, batch, hyper)
        w_max = self.member_value("w_max", hyper)
        obs, actions = batch["observations"], batch["actions"]
        low_goals, high_goals = batch["low_actor_goals"], batch["actor_goals"]
        targets = batch["high_actor_targets"]
        b = obs.shape[1]
        with torch.no_grad():
            # One pass of φ over the five (state, goal) pairs the actors need, [s; s'; s; t; s] × [w; w; g_h; g_h; t],
            # and one of V over the first four (both advantages); φ([s; w]) is also the low actor's input and
            # φ([s; t]) the high actor's target.
            states = torch.cat([obs, batch["next_observations"], obs, targets], 1)
            reps = self.goal_rep(params, torch.cat([states, obs], 1),
                                 torch.cat([low_goals, low_goals, high_goals, high_goals, targets], 1))  # fmt: skip
            v = self.value_of_rep(params, states, reps[:, : 4 * b]).mean(dim=1)
            low_adv, high_adv = v[:, b : 2 * b] - v[:, :b], v[:, 3 * b :] - v[:, 2 * b : 3 * b]
            low_reps, high_targets = reps[:, :b], reps[:, 4 * b :]
        low_weights = awr_weights(low_adv, self.level_temperature("low_alpha", temperature, hyper), w_max)
        low_log_prob = gaussian_log_prob(self.low_mean(params, obs, low_reps), actions)
        low_loss = -(low_weights * low_log_prob).mean(dim=1)
        high_weights = awr_weights(high_adv, self.level_temperature("high_alpha", temperature, hyper), w_max)
        high_log_prob = gaussian_log_prob(self.high_mean(params, obs, high_goals), high_targets)
        high_loss = -(high_weights * high_log_prob).mean(dim=1)
        info.update(
            {
                "low_actor/loss": low_loss.detach(),
                "low_actor/adv": low_adv.mean(dim=1),
                "low_actor/weight": low_weights.mean(dim=1),
                "low_actor/log_prob": low_log_prob.detach().mean(dim=1),
                "high_actor/loss": high_loss.detach(),
                "high_actor/adv": high_adv.mean(dim=1),
                "high_actor/weight": high_weights.mean(dim=1),
                "high_actor/log_prob": high_log_prob.detach().mean(dim=1),
                "actor/advantages": low_adv,
            }
        )
        return value_loss + low_loss + high_loss, info

    def level_temperature(self, name: str, temperature: torch.Tensor, hyper: dict[str, torch.Tensor] | None):
        """The AWR temperature ``[M]`` of one level (``name``: ``low_alpha`` or ``high_alpha``): the member's own
        value where it carries one, else the config's where it sets one, else the member's α."""
        value = self.member_value(name, hyper)  # [M, 1] per member (NaN: the member's α), or the config's (NaN: α)
        if isinstance(value, torch.Tensor):
            value = value.reshape(-1).to(temperature.dtype)
            return torch.where(torch.isnan(value), temperature, value)
        return temperature if math.isnan(value) else torch.full_like(temperature, value)

    def _value_loss(self, params: Params, target: Params, batch: Batch, hyper) -> tuple[torch.Tensor, dict]:
        discount = self.member_value("discount", hyper)
        discount_heads = discount.unsqueeze(1) if isinstance(discount, torch.Tensor) else discount
        obs, next_obs, goals = batch["observations"], batch["next_observations"], batch["value_goals"]
        rewards, masks = batch["rewards"].unsqueeze(1), batch["masks"].unsqueeze(1)  # [M, 1, B]
        b = obs.shape[1]
        reps = self.goal_rep(params, obs, goals)  # φ([s; g_v]), with gradient (the value loss trains φ)
        with torch.no_grad():
            next_reps = self.goal_rep(params, next_obs, goals)
            target_v = self.value_of_rep(target, torch.cat([next_obs, obs], 1), torch.cat([next_reps, reps], 1))
            next_v_t, v_t = target_v[..., :b], target_v[..., b:]  # [M, 2, B]
            q = rewards[:, 0] + discount * masks[:, 0] * next_v_t.min(dim=1).values
            weight = expectile_weight(q - v_t.mean(dim=1), self.member_value("expectile", hyper)).unsqueeze(1)
            q_heads = rewards + discount_heads * masks * next_v_t
        v = self.value_of_rep(params, obs, reps)
        value_loss = (weight * (q_heads - v) ** 2).mean(dim=2).sum(dim=1)
        return value_loss, {"value/loss": value_loss.detach(), "value/v_mean": v.detach().mean(dim=(1, 2))}

    # ---------------------------------------------------------------- acting and diagnostics

    def actor_mean(self, params: Params, observations: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """``μ_l([s, ℓ(μ_h([s, g]))])``: the high level's mean representation, renormalised, to the low level."""
        return self.low_mean(params, observations, length_normalise(self.high_mean(params, observations, goals)))

    @torch.no_grad()
    def advantage(self, params, observations, actions, next_observations, goals) -> torch.Tensor:
        b = observations.shape[1]
        v = self._v(params, torch.cat([next_observations, observations], 1), torch.cat([goals, goals], 1))
        return v[:, :b] - v[:, b:]

    @torch.no_grad()
    def high_advantage(self, params, observations, targets, goals) -> torch.Tensor:
        """The high level's ``V(t, g) − V(s, g)`` ``[M, B]`` (t: the subgoal targets)."""
        b = observations.shape[1]
        v = self._v(params, torch.cat([targets, observations], 1), torch.cat([goals, goals], 1))
        return v[:, :b] - v[:, b:]

    @torch.no_grad()
    def goal_score(self, params, observations, goals) -> torch.Tensor:
        return self._v(params, observations, goals)
