"""The shared policy extractor of all four agents: a goal-conditioned Gaussian actor trained with AWR.

Actor (OGBench's GCActor with ``const_std``): MLP(actor_hidden) on ``[s, g]`` with GELU after every layer and no
LayerNorm, then a linear mean head (Xavier bound × 0.1); σ = 1, no tanh squash. Evaluation acts with clip(μ, −1, 1).

AWR loss (paper, "Policy extraction with AWR"): ``w = min(exp(α·A), w_max)`` with no gradient through ``w``, and
``L_π = −mean_B[w · log π(a | s, g)]``, per member with its own temperature α (and its own w_max where members carry
one, :mod:`gcrl_hpo.agents.hyper`).

Precision (:mod:`gcrl_hpo.agents.precision`): with bfloat16 the actor's hidden layers run in bfloat16; the mean head,
the log-probability, the AWR weights (an exponential of α·A, whose argument must keep float32's resolution) and the
mean over the batch stay float32.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from gcrl_hpo.agents.nn import linear, linear_spec, mlp, mlp_specs
from gcrl_hpo.agents.params import ParamSpec

ACTOR_PREFIX = "actor/pi"
LOG_2PI = math.log(2 * math.pi)
#: The logged ``[M, B]`` advantage vector of a step (not a scalar: the trainer takes it out of the logged values).
ADVANTAGES_KEY = "actor/advantages"


def actor_specs(obs_dim: int, action_dim: int, hidden: Sequence[int]) -> list[ParamSpec]:
    return [
        *mlp_specs(ACTOR_PREFIX, 2 * obs_dim, hidden, layer_norm=False, activate_final=True),
        *linear_spec(f"{ACTOR_PREFIX}/mean", hidden[-1], action_dim, gain=0.1),
    ]


def actor_mean(
    params: dict[str, torch.Tensor],
    observations: torch.Tensor,
    goals: torch.Tensor,
    num_hidden: int,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """μ(s, g): ``[M, B, obs]`` × 2 → ``[M, B, act]``, float32 (the trunk computes in ``dtype``, the mean head in
    float32)."""
    features = mlp(
        params,
        ACTOR_PREFIX,
        torch.cat([observations, goals], dim=-1),
        num_hidden,
        layer_norm=False,
        activate_final=True,
        dtype=dtype,
    )
    return linear(params, f"{ACTOR_PREFIX}/mean", features)


def gaussian_log_prob(mean: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """log N(a; μ, I) summed over action dimensions: ``[M, B, act]`` → ``[M, B]``."""
    return -0.5 * ((actions - mean) ** 2).sum(-1) - 0.5 * actions.shape[-1] * LOG_2PI


def awr_weights(advantages: torch.Tensor, temperature: torch.Tensor, w_max: float | torch.Tensor) -> torch.Tensor:
    """``w = min(exp(α·A), w_max)``: advantages ``[M, B]``, temperature α ``[M]`` → ``[M, B]``.

    ``w_max``: one float for every member, or a per-member ``[M, 1]`` (or ``[M]``) tensor."""
    weights = torch.exp(advantages * temperature.unsqueeze(1))
    if isinstance(w_max, torch.Tensor):
        return torch.minimum(weights, w_max.reshape(-1, 1).to(weights.dtype))
    return weights.clamp(max=w_max)


def awr_actor_loss(
    params: dict[str, torch.Tensor],
    observations: torch.Tensor,
    goals: torch.Tensor,
    actions: torch.Tensor,
    advantages: torch.Tensor,
    temperature: torch.Tensor,
    num_hidden: int,
    w_max: float | torch.Tensor,
    dtype: torch.dtype | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-member AWR loss ``[M]`` and logged values: scalars ``[M]`` (advantage mean, weight mean, log-prob mean)
    and ``actor/advantages`` ``[M, B]``, the step's advantage vector (the trainer keeps the last one, for the
    training-time ESS of the phase-resolved concentration table). ``w_max``: a float, or per member ``[M, 1]``."""
    weights = awr_weights(advantages.detach(), temperature, w_max)
    mean = actor_mean(params, observations, goals, num_hidden, dtype)
    log_prob = gaussian_log_prob(mean, actions)
    loss = -(weights * log_prob).mean(dim=1)
    info = {
        "actor/adv": advantages.detach().mean(dim=1),
        "actor/weight": weights.mean(dim=1),
        "actor/log_prob": log_prob.detach().mean(dim=1),
        ADVANTAGES_KEY: advantages.detach(),
    }
    return loss, info
