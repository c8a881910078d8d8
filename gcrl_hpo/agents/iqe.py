"""The interval quasimetric embedding (IQE) distance of QRL (spec §3), in float32 whatever the agent's precision.

Split two latents ``x = φ(s)``, ``y = φ(g)`` ∈ R^latent into K = latent / 8 components of 8. For component k,
``d_k`` is the Lebesgue length of ``∪_{j: x_j < y_j} [x_j, y_j]`` (:func:`interval_union_length`, with its exact
gradient), and ``d(s, g) = α_m · mean_k d_k + (1 − α_m) · max_k d_k`` with ``α_m = sigmoid(p)``
(:func:`iqe_distance`).
"""

from __future__ import annotations

import torch

DIM_PER_COMPONENT = 8


def _union_endpoints(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Which endpoints bound the union of the intervals ``[x_j, y_j]`` (those with ``x_j < y_j``), in sorted order.

    Sweep over the intervals sorted by their start ``x`` keeping the running maximum ``R`` of the ends seen so far:
    an interval *starts* a connected piece of the union when it is non-empty and ``x_j ≥ R`` (no earlier interval
    reaches it; touching pieces are counted as two, which gives the same length); it *raises* ``R`` when
    ``y_j > R``. A piece ends at the last interval that raises ``R`` before the next start. Empty intervals need no
    masking: their end ``y_j ≤ x_j`` is at most the start of every later interval, so they never block a start or a
    raise.

    Args:
        x, y: ``[..., n]`` interval starts and ends.
    Returns:
        ``xs``, ``ys`` ``[..., n]``: the intervals in order of ``x``; ``order`` ``[..., n]`` int64, their positions
        in the input; ``starts``, ``ends`` ``[..., n]`` (dtype of ``x``): 1 where ``xs`` is a piece's left end,
        resp. ``ys`` its right end, so the union length is ``Σ ends · ys − Σ starts · xs``.
    """
    xs, order = x.sort(dim=-1)
    ys = y.gather(-1, order)
    n = x.shape[-1]
    starts = torch.ones_like(xs, dtype=torch.bool)  # column 0 always passes the reach test
    raises = torch.ones_like(starts)
    reach = ys[..., 0]
    for j in range(1, n):
        torch.ge(xs[..., j], reach, out=starts[..., j])
        torch.gt(ys[..., j], reach, out=raises[..., j])
        reach = torch.maximum(reach, ys[..., j])
    nonempty = xs < ys
    starts &= nonempty
    raises &= nonempty
    # Right to left: ``closes`` = the next interval that raises R starts a new piece (or there is none).
    stays = ~raises
    ends = torch.empty_like(starts)
    closes = torch.ones_like(starts[..., 0])
    for j in range(n - 1, -1, -1):
        torch.logical_and(raises[..., j], closes, out=ends[..., j])
        closes = starts[..., j] | (closes & stays[..., j])
    return xs, ys, order, starts.to(x.dtype), ends.to(x.dtype)


class _IntervalUnionLength(torch.autograd.Function):
    """Union length with its exact gradient: +1 on the ``y`` that end a piece, −1 on the ``x`` that start one."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        xs, ys, order, starts, ends = _union_endpoints(x, y)
        ctx.save_for_backward(order, starts, ends)
        return (ends * ys).sum(-1) - (starts * xs).sum(-1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        order, starts, ends = ctx.saved_tensors
        grad = grad.unsqueeze(-1)
        grad_x = grad_y = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.zeros_like(starts).scatter_(-1, order, -grad * starts)
        if ctx.needs_input_grad[1]:
            grad_y = torch.zeros_like(ends).scatter_(-1, order, grad * ends)
        return grad_x, grad_y


def interval_union_length(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Lebesgue length of ``∪_{j: x_j < y_j} [x_j, y_j]`` over the last axis: ``[..., n]`` × 2 → ``[...]``.

    One sort of the ``n`` starts per row and a sweep; the gradient is exact almost everywhere (∂/∂y_j = 1 where
    ``y_j`` ends a connected piece of the union, ∂/∂x_j = −1 where ``x_j`` starts one, 0 otherwise).
    """
    x, y = torch.broadcast_tensors(x, y)
    return _IntervalUnionLength.apply(x, y)


def iqe_distance(
    latent_x: torch.Tensor,
    latent_y: torch.Tensor,
    alpha_logit: torch.Tensor,
    dim_per_component: int = DIM_PER_COMPONENT,
) -> torch.Tensor:
    """IQE quasimetric ``d(x → y) = α_m · mean_k d_k + (1 − α_m) · max_k d_k`` with ``α_m = sigmoid(p)``.

    Args:
        latent_x, latent_y: ``[M, N, latent]`` (φ of the sources and of the targets).
        alpha_logit: p, ``[M, 1]`` (or ``[M]``).
    Returns:
        ``[M, N]``.
    """
    shape = (latent_x.shape[-1] // dim_per_component, dim_per_component)
    components = interval_union_length(latent_x.unflatten(-1, shape), latent_y.unflatten(-1, shape))  # [M, N, K]
    alpha = torch.sigmoid(alpha_logit.reshape(-1, 1))
    return alpha * components.mean(-1) + (1 - alpha) * components.amax(-1)
