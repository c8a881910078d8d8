"""The second policy extractor: DDPG+BC (OGBench's default for GCIQL, QRL and CRL; spec §0).

The actor is the one of :mod:`gcrl_hpo.agents.awr` (Gaussian, σ = 1, no tanh squash). With a constant σ the action
DDPG+BC climbs is the mode, ``â = clip(μ(s, g_π), −1, 1)``, and each agent supplies ``Q̂(â)``, its critic's value of
that action with the critic parameters frozen: the gradient reaches the actor through ``â`` only, never the critic.
Per member, with means over the batch axis only and the member's own α:

``L_π = −mean_B(Q̂) / sg(mean_B |Q̂| + 1e-6) − α · mean_B(log π(a | s, g_π))``

The first term is the Q value rescaled to unit size (so α means the same whatever the scale of the critic); the second
is behaviour cloning of the dataset action ``a`` (with σ = 1, ``α · mean(½‖a − μ‖²)`` plus a constant).

Precision (:mod:`gcrl_hpo.agents.precision`): with bfloat16 the actor's hidden layers and those of the critic that
scores ``â`` run in bfloat16; μ, ``â``, ``Q̂`` (a float32 output layer, or for CRL a dot product summed in float32), the
normalisation, the log-probability and every mean are float32.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from gcrl_hpo.agents.awr import actor_mean, gaussian_log_prob
from gcrl_hpo.agents.nn import widen

#: Added to ``mean_B |Q̂|`` before it divides the Q term.
Q_SCALE_EPS = 1e-6


def frozen(params: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The same named views with their gradient cut (``sg(θ)``): a critic evaluated on them passes gradients to its
    inputs, not to its parameters."""
    return {name: tensor.detach() for name, tensor in params.items()}


def ddpgbc_actor_loss(
    params: dict[str, torch.Tensor],
    observations: torch.Tensor,
    goals: torch.Tensor,
    actions: torch.Tensor,
    q_of_action: Callable[[torch.Tensor], torch.Tensor],
    temperature: torch.Tensor,
    num_hidden: int,
    dtype: torch.dtype | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-member DDPG+BC loss ``[M]`` and logged scalars ``[M]``.

    Args:
        observations, goals: s and g_π ``[M, B, obs]``; actions: the dataset actions a ``[M, B, act]``.
        q_of_action: ``â [M, B, act] → Q̂ [M, B]``, the agent's critic value of ``â`` on (s, g_π), evaluated with
            frozen critic parameters (:func:`frozen`) so that only ``â`` carries a gradient.
        temperature: α ``[M]``, the behaviour-cloning coefficient of each member.
    Returns:
        the loss and ``actor/q`` (mean Q̂), ``actor/q_scale`` (mean |Q̂|, the divisor), ``actor/bc_log_prob``
        (mean log π(a | s, g_π)) and ``actor/mse`` (mean over the batch of ‖a − μ‖² / act). No ``actor/advantages``:
        DDPG+BC weighs no samples.
    """
    mean = actor_mean(params, observations, goals, num_hidden, dtype)  # μ  [M, B, act] float32
    q = widen(q_of_action(mean.clamp(-1.0, 1.0)))  # Q̂  [M, B]
    q_scale = q.detach().abs().mean(dim=1) + Q_SCALE_EPS  # sg(mean |Q̂| + 1e-6)  [M]
    log_prob = gaussian_log_prob(mean, actions)  # [M, B]
    loss = -q.mean(dim=1) / q_scale - temperature * log_prob.mean(dim=1)
    info = {
        "actor/q": q.detach().mean(dim=1),
        "actor/q_scale": q_scale,
        "actor/bc_log_prob": log_prob.detach().mean(dim=1),
        "actor/mse": (actions - mean.detach()).square().mean(dim=(1, 2)),
    }
    return loss, info
