"""SAC: soft actor-critic for the online locomotion experts that collect OGBench's maze datasets (OGBench's
``impls/agents/sac.py`` recipe, as batched members). Not a goal-conditioned agent: it is not in ``AGENTS``.

Networks (every parameter with a leading member axis, flat ``[M, P]`` rows):

- ``critic``: an ensemble of two Q(s, a) MLPs on ``[s, a]``, hidden ``critic_hidden`` with GELU, no LayerNorm by
  default, and a target copy Q̄ (EMA, τ, on the parameters before each step);
- ``actor``: an MLP trunk (GELU after every layer) with two linear heads, μ(s) and log σ(s) (state-dependent std),
  both Xavier-uniform × 0.1 (variance scaling 0.01); log σ is clipped to ``[log_std_min, log_std_max]`` and the
  action is ``a = tanh(u)``, ``u ~ N(μ, σ²)``;
- ``alpha``: log α, a scalar per member (α = exp(log α), initially 1).

Losses per member (batch means; ε, ε' are standard normal noise drawn by the caller, so the losses are pure functions):

- critic: ``a' = tanh(μ(s') + σ(s')ε')``, ``y = r + γ·m·(min_i Q̄_i(s', a') − α·log π(a'|s'))`` (no gradient),
  ``L_Q = mean_{i,B}(Q_i(s, a) − y)²``;
- actor: ``ã = tanh(μ(s) + σ(s)ε)``, ``L_π = mean_B(α·log π(ã|s) − min_i Q_i(s, ã))`` (α and the critic's parameters
  held fixed; the gradient flows through ã);
- temperature: ``L_α = α·(H − H̄)`` with ``H = −mean_B log π(ã|s)`` (no gradient through H) and the target entropy
  ``H̄ = −target_entropy_multiplier·|A|``. The gradient on log α is therefore ``α·(H − H̄)``: this is OGBench's
  parameterisation (the loss is linear in α, not in log α as in some SAC implementations).

The total loss ``L_Q + L_π + L_α`` touches each group through its own term only, so one Adam over the whole row is
three Adams, as in OGBench (one optax Adam over all modules).

log π of the squashed Gaussian: ``Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh² u_j)]`` with the stable
``log(1 − tanh² u) = 2(log 2 − u − softplus(−2u))`` (distrax's Tanh bijector).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from gcrl_hpo.agents.nn import linear, linear_spec, mlp, mlp_specs
from gcrl_hpo.agents.params import ParamLayout, ParamSpec

Params = dict[str, torch.Tensor]
Batch = dict[str, torch.Tensor]

CRITIC = "critic/q"
ACTOR_TRUNK = "actor/trunk"
ACTOR_MEAN = "actor/mean"
ACTOR_LOG_STD = "actor/log_std"
LOG_ALPHA = "alpha/log_alpha"
LOG_2PI = math.log(2 * math.pi)
LOG_2 = math.log(2.0)

#: Keys of a SAC batch: ``[M, B, ·]`` transitions and ``[M, B, A]`` standard normal noise for the two action samples.
BATCH_KEYS = ("observations", "actions", "rewards", "masks", "next_observations", "actor_noise", "next_actor_noise")


@dataclass(frozen=True)
class SACConfig:
    """SAC hyperparameters; the defaults are OGBench's for the ant expert (``impls/agents/sac.py``)."""

    actor_hidden: tuple[int, ...] = (256, 256)
    critic_hidden: tuple[int, ...] = (256, 256)
    layer_norm: bool = False
    batch_size: int = 256
    learning_rate: float = 1e-4
    discount: float = 0.99
    tau: float = 0.005
    target_entropy_multiplier: float = 0.5
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    #: Xavier bound multiplier of the μ and log σ heads (OGBench's ``actor_fc_scale`` 0.01 is a variance scale).
    actor_head_gain: float = 0.1
    min_q: bool = True

    def __post_init__(self) -> None:
        for name in ("actor_hidden", "critic_hidden"):
            dims = tuple(int(d) for d in getattr(self, name))
            if not dims or min(dims) < 1:
                raise ValueError(f"{name} must be a non-empty list of positive widths, got {getattr(self, name)!r}")
            object.__setattr__(self, name, dims)
        checks = {
            "batch_size": (self.batch_size >= 1, ">= 1"),
            "learning_rate": (self.learning_rate > 0, "> 0"),
            "discount": (0 < self.discount < 1, "in (0, 1)"),
            "tau": (0 < self.tau <= 1, "in (0, 1]"),
            "target_entropy_multiplier": (math.isfinite(self.target_entropy_multiplier), "finite"),
            "log_std_min": (self.log_std_min < self.log_std_max, "< log_std_max"),
            "actor_head_gain": (self.actor_head_gain > 0, "> 0"),
        }
        for name, (ok, allowed) in checks.items():
            if not ok:
                raise ValueError(f"SAC config field {name}={getattr(self, name)!r} is invalid: must be {allowed}")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["actor_hidden"] = list(self.actor_hidden)
        out["critic_hidden"] = list(self.critic_hidden)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SACConfig:
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown SAC config field(s) {sorted(unknown)}")
        return cls(**data)


def squashed_gaussian(
    mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample ``a = tanh(μ + σ·ε)`` and its log-density: ``[…, A]`` → (``[…, A]``, ``[…]``)."""
    pre_tanh = mean + log_std.exp() * noise
    gaussian = (-0.5 * noise.square() - log_std - 0.5 * LOG_2PI).sum(-1)
    log_one_minus_tanh_sq = 2.0 * (LOG_2 - pre_tanh - F.softplus(-2.0 * pre_tanh))
    return torch.tanh(pre_tanh), gaussian - log_one_minus_tanh_sq.sum(-1)


class SAC:
    """A batched SAC description: the layout and pure loss functions (the online trainer owns tensors and loop).

    Args:
        config: hyperparameters.
        obs_dim: observation size (29 for the ant expert: ant state without xy + unit direction).
        action_dim: action size (8 for the ant).
    """

    name = "sac"
    target_group = "critic"

    def __init__(self, config: SACConfig, obs_dim: int, action_dim: int):
        self.config = config
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.layout = ParamLayout(self.specs())
        self.target_layout = self.layout.sub_layout(self.target_group)
        self.actor_layout = self.layout.sub_layout("actor")

    @property
    def target_entropy(self) -> float:
        """H̄ = −multiplier·|A| (−4 for the ant)."""
        return -self.config.target_entropy_multiplier * self.action_dim

    def specs(self) -> list[ParamSpec]:
        cfg = self.config
        critic = mlp_specs(CRITIC, self.obs_dim + self.action_dim, (*cfg.critic_hidden, 1), cfg.layer_norm, ensemble=2)
        width = cfg.actor_hidden[-1]
        actor = [
            *mlp_specs(ACTOR_TRUNK, self.obs_dim, cfg.actor_hidden, layer_norm=False, activate_final=True),
            *linear_spec(ACTOR_MEAN, width, self.action_dim, gain=cfg.actor_head_gain),
            *linear_spec(ACTOR_LOG_STD, width, self.action_dim, gain=cfg.actor_head_gain),
        ]
        return [*critic, *actor, ParamSpec(LOG_ALPHA, (1,), init="zeros")]

    def q_values(self, params: Params, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Both heads ``[M, 2, B]`` of Q(s, a) (``params`` may be the critic's target views)."""
        x = torch.cat([observations, actions], dim=-1)
        cfg = self.config
        return mlp(params, CRITIC, x, len(cfg.critic_hidden) + 1, cfg.layer_norm, ensemble=2)[..., 0]

    def _reduce_q(self, q: torch.Tensor) -> torch.Tensor:
        return q.min(dim=1).values if self.config.min_q else q.mean(dim=1)

    def actor_distribution(self, params: Params, observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """μ(s) and the clipped log σ(s): ``[M, B, obs]`` → 2 × ``[M, B, A]`` (``params``: full or actor views)."""
        cfg = self.config
        features = mlp(params, ACTOR_TRUNK, observations, len(cfg.actor_hidden), layer_norm=False, activate_final=True)
        mean = linear(params, ACTOR_MEAN, features)
        log_std = linear(params, ACTOR_LOG_STD, features).clamp(cfg.log_std_min, cfg.log_std_max)
        return mean, log_std

    def deterministic_actions(self, params: Params, observations: torch.Tensor) -> torch.Tensor:
        """``tanh(μ(s))``, the expert's action at temperature 0 (evaluation and data collection)."""
        return torch.tanh(self.actor_distribution(params, observations)[0])

    def alpha(self, params: Params) -> torch.Tensor:
        """α = exp(log α), ``[M]``."""
        return params[LOG_ALPHA][:, 0].exp()

    def losses(self, params: Params, target: Params, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Total loss per member ``[M]`` (critic + actor + temperature) and logged scalars ``[M]``.

        Args:
            params: views of the online ``[M, P]`` row (the gradient flows into them).
            target: views of the target critic.
            batch: :data:`BATCH_KEYS`: ``observations`` / ``next_observations`` ``[M, B, obs]``, ``actions``
                ``[M, B, A]``, ``rewards`` / ``masks`` ``[M, B]`` (mask 0 at a true termination) and
                ``actor_noise`` / ``next_actor_noise`` ``[M, B, A]`` standard normal.
        """
        cfg = self.config
        obs, next_obs = batch["observations"], batch["next_observations"]
        alpha_now = self.alpha(params).detach().unsqueeze(1)  # [M, 1]

        with torch.no_grad():
            next_mean, next_log_std = self.actor_distribution(params, next_obs)
            next_actions, next_log_probs = squashed_gaussian(next_mean, next_log_std, batch["next_actor_noise"])
            next_q = self._reduce_q(self.q_values(target, next_obs, next_actions))  # [M, B]
            soft_next = next_q - alpha_now * next_log_probs
            target_q = batch["rewards"] + cfg.discount * batch["masks"] * soft_next  # [M, B]
        q = self.q_values(params, obs, batch["actions"])  # [M, 2, B]
        critic_loss = (q - target_q.unsqueeze(1)).square().mean(dim=(1, 2))

        mean, log_std = self.actor_distribution(params, obs)
        actions, log_probs = squashed_gaussian(mean, log_std, batch["actor_noise"])
        frozen_critic = {key: value.detach() for key, value in params.items() if key.startswith(CRITIC)}
        q_actor = self._reduce_q(self.q_values(frozen_critic, obs, actions))
        actor_loss = (alpha_now * log_probs - q_actor).mean(dim=1)

        entropy = -log_probs.detach().mean(dim=1)  # [M]
        alpha = self.alpha(params)
        alpha_loss = alpha * (entropy - self.target_entropy)

        info = {
            "critic/loss": critic_loss.detach(),
            "critic/q_mean": q.detach().mean(dim=(1, 2)),
            "actor/loss": actor_loss.detach(),
            "actor/entropy": entropy,
            "actor/std": log_std.detach().exp().mean(dim=(1, 2)),
            "alpha/loss": alpha_loss.detach(),
            "alpha/value": alpha.detach(),
        }
        return critic_loss + actor_loss + alpha_loss, info
