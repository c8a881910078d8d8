"""One Adam per member over a flat ``[M, P]`` parameter tensor, each member with its own learning rate η.

Matches optax's ``adam`` defaults (β1 0.9, β2 0.999, eps 1e-8 added to √v̂, no weight decay, no clipping), with a step
counter per member. A member that is not *active* (diverged, or frozen for any reason) keeps its parameters, moments
and counter exactly; its gradient may be NaN without touching anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class AdamState:
    """Optimiser state of M members: first and second moments ``[M, P]`` and step counters ``[M]`` (int64)."""

    exp_avg: torch.Tensor
    exp_avg_sq: torch.Tensor
    count: torch.Tensor

    @classmethod
    def zeros_like(cls, params: torch.Tensor) -> AdamState:
        return cls(
            exp_avg=torch.zeros_like(params),
            exp_avg_sq=torch.zeros_like(params),
            count=torch.zeros(params.shape[0], dtype=torch.int64, device=params.device),
        )


class BatchedAdam:
    """Adam with a per-member learning rate ``[M]``.

    Args:
        learning_rates: η per member, ``[M]``.
    """

    def __init__(self, learning_rates: torch.Tensor, beta1: float = 0.9, beta2: float = 0.999, eps: float = 1e-8):
        self.learning_rates = learning_rates.to(torch.float32)
        self.beta1 = beta1
        self.beta2 = beta2
        self.eps = eps

    @torch.no_grad()
    def step(self, params: torch.Tensor, grads: torch.Tensor, state: AdamState, active: torch.Tensor) -> None:
        """Update ``params`` ``[M, P]`` in place from ``grads`` ``[M, P]`` for the members where ``active`` ``[M]``."""
        mask = active.to(params.dtype).unsqueeze(1)  # [M, 1]
        grads = torch.where(active.unsqueeze(1), grads, 0.0)
        state.exp_avg.add_(mask * (1 - self.beta1) * (grads - state.exp_avg))
        state.exp_avg_sq.add_(mask * (1 - self.beta2) * (grads * grads - state.exp_avg_sq))
        state.count.add_(active.to(torch.int64))
        count = state.count.clamp(min=1).to(params.dtype)
        bias1 = 1 - self.beta1**count  # [M]
        bias2 = 1 - self.beta2**count
        step_size = (self.learning_rates * active.to(params.dtype) / bias1).unsqueeze(1)
        denom = (state.exp_avg_sq / bias2.unsqueeze(1)).sqrt_().add_(self.eps)
        params.addcdiv_(state.exp_avg * step_size, denom, value=-1.0)
