"""One Adam per member over a flat ``[M, P]`` parameter tensor, each member with its own learning rate η.

Matches optax's ``adam`` defaults (β1 0.9, β2 0.999, eps 1e-8 added to √v̂, no weight decay, no clipping), with a step
counter per member. A member that is not *active* (diverged, or frozen for any reason) keeps its parameters, moments
and counter exactly; its gradient may be NaN without touching anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

#: Elements of one column block of the CPU update (:meth:`BatchedAdam.step`): 2^16 float32 elements are 256 KiB per
#: array, so the block's five arrays fit a core's L2 cache.
CPU_BLOCK_ELEMENTS = 1 << 16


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
        """Update ``params`` ``[M, P]`` in place from ``grads`` ``[M, P]`` for the members where ``active`` ``[M]``.

        On a CPU outside ``torch.compile`` the update runs over column blocks of :data:`CPU_BLOCK_ELEMENTS` elements,
        so each block's moments, parameters and two temporaries stay in the cache through the update's passes instead
        of every pass streaming the whole ``[M, P]`` from memory; the arithmetic is the same, element by element
        (bit-identical results). Compiled (the trainer's ``compile``), one graph that inductor fuses."""
        mask = active.to(params.dtype).unsqueeze(1)  # [M, 1]
        first = mask * (1 - self.beta1)
        second = mask * (1 - self.beta2)
        state.count.add_(active.to(torch.int64))
        count = state.count.clamp(min=1).to(params.dtype)
        bias1 = 1 - self.beta1**count  # [M]
        bias2 = (1 - self.beta2**count).unsqueeze(1)
        step_size = (self.learning_rates * active.to(params.dtype) / bias1).unsqueeze(1)
        keep = active.unsqueeze(1)
        blocked = params.device.type == "cpu" and not torch.compiler.is_compiling()
        columns = max(1, CPU_BLOCK_ELEMENTS // max(1, params.shape[0])) if blocked else params.shape[1]
        for start in range(0, params.shape[1], columns):
            block = slice(start, start + columns)
            self._update_block(params[:, block], grads[:, block], state.exp_avg[:, block],
                               state.exp_avg_sq[:, block], keep, first, second, bias2, step_size)  # fmt: skip

    def _update_block(self, params, grads, exp_avg, exp_avg_sq, keep, first, second, bias2, step_size) -> None:
        """One block of :meth:`step`: m += (1−β1)(g − m), v += (1−β2)(g² − v), p −= η/(1−β1ᵗ) · m / (√(v/(1−β2ᵗ))
        + ε), with inactive members' gradients zeroed and their coefficients 0 (so nothing of theirs changes)."""
        grads = torch.where(keep, grads, 0.0)  # a NaN gradient of an inactive member touches nothing
        scratch = torch.sub(grads, exp_avg).mul_(first)
        exp_avg.add_(scratch)
        torch.mul(grads, grads, out=scratch).sub_(exp_avg_sq).mul_(second)
        exp_avg_sq.add_(scratch)
        denom = torch.div(exp_avg_sq, bias2, out=scratch).sqrt_().add_(self.eps)
        params.addcdiv_(torch.mul(exp_avg, step_size, out=grads), denom, value=-1.0)
