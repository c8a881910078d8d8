"""Batched networks: every weight has a leading member axis, so M members run as one ``bmm`` per layer.

Shapes: ``M`` members, ``E`` ensemble copies, ``B`` batch rows. An ensemble folds into the member axis for the matrix
products (``[M·E, B, ·]``), so a two-headed critic of M members costs one ``bmm`` of ``M·E`` per layer.

The blocks follow OGBench's: Linear → GELU (tanh approximation) → LayerNorm (eps 1e-6, learnable scale and bias) on
hidden layers, Xavier-uniform weights, zero biases.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from gcrl_hpo.agents.params import ParamSpec

LAYER_NORM_EPS = 1e-6
_GELU_C = 2.0 * math.sqrt(2.0 / math.pi)


def gelu_tanh(x: torch.Tensor) -> torch.Tensor:
    """The tanh approximation of GELU, 0.5·x·(1 + tanh(√(2/π)(x + 0.044715x³))) (jax.nn.gelu's default).

    Eager, this is PyTorch's own kernel. Under ``torch.compile`` it is written as the identical
    x·σ(2√(2/π)(x + 0.044715x³)) (0.5(1 + tanh z) = σ(2z); the two differ by float rounding, ≤ 5e-7 here): the
    fused CPU kernel evaluates an exponential much faster than a tanh, which halves the cost of a fused
    GELU + LayerNorm block (forward and backward) on this machine's CPU.
    """
    if torch.compiler.is_compiling():
        return x * torch.sigmoid(_GELU_C * (x + 0.044715 * x * x * x))
    return F.gelu(x, approximate="tanh")


def widen(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is a 16-bit float tensor, else unchanged (float64 stays float64)."""
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x


def mlp_specs(
    prefix: str,
    in_dim: int,
    dims: Sequence[int],
    layer_norm: bool,
    ensemble: int = 0,
    activate_final: bool = False,
) -> list[ParamSpec]:
    """Parameter specs of an MLP ``in_dim → dims[0] → … → dims[-1]``; ``ensemble > 0`` adds an ``[E]`` axis."""
    lead = (ensemble,) if ensemble else ()
    specs: list[ParamSpec] = []
    width = in_dim
    for layer, out in enumerate(dims):
        specs.append(ParamSpec(f"{prefix}/{layer}/w", (*lead, width, out)))
        specs.append(ParamSpec(f"{prefix}/{layer}/b", (*lead, out), init="zeros"))
        hidden = layer < len(dims) - 1 or activate_final
        if hidden and layer_norm:
            specs.append(ParamSpec(f"{prefix}/{layer}/ln_scale", (*lead, out), init="ones"))
            specs.append(ParamSpec(f"{prefix}/{layer}/ln_bias", (*lead, out), init="zeros"))
        width = out
    return specs


def linear_spec(prefix: str, in_dim: int, out_dim: int, gain: float = 1.0) -> list[ParamSpec]:
    return [ParamSpec(f"{prefix}/w", (in_dim, out_dim), gain=gain), ParamSpec(f"{prefix}/b", (out_dim,), init="zeros")]


def _fold(tensor: torch.Tensor, ensemble: int) -> torch.Tensor:
    """``[M, E, …]`` → ``[M·E, …]`` (copies only where the layout cannot be merged, e.g. weights of a flat row)."""
    return tensor.reshape(tensor.shape[0] * ensemble, *tensor.shape[2:]) if ensemble else tensor


def linear(
    params: dict[str, torch.Tensor],
    prefix: str,
    x: torch.Tensor,
    ensemble: int = 0,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """``x @ W + b`` per member: ``x`` ``[M(·E), B, in]`` → ``[M(·E), B, out]``.

    Computed in ``dtype``, or in the parameters' own dtype when it is ``None``. The parameters are float32 masters;
    for a bfloat16 ``dtype`` they are cast on the way in (the gradient reaches the masters in float32 through the
    cast), and ``x`` is cast to the compute dtype whatever it came in as.
    """
    weight = _fold(params[f"{prefix}/w"], ensemble)
    bias = _fold(params[f"{prefix}/b"], ensemble)
    if dtype is not None and weight.dtype != dtype:
        weight, bias = weight.to(dtype), bias.to(dtype)
    if x.dtype != weight.dtype:
        x = x.to(weight.dtype)
    return torch.baddbmm(bias.unsqueeze(1), x, weight)


def mlp(
    params: dict[str, torch.Tensor],
    prefix: str,
    x: torch.Tensor,
    num_layers: int,
    layer_norm: bool,
    ensemble: int = 0,
    activate_final: bool = False,
    dtype: torch.dtype | None = None,
    output_dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Run an MLP of :func:`mlp_specs`.

    Args:
        x: ``[M, B, in]``; with ``ensemble = E`` the same input feeds every copy.
        dtype: the compute dtype of the hidden layers after the first (matrix products, GELU, LayerNorm; for
            bfloat16 LayerNorm's statistics are still accumulated in float32 by PyTorch's kernels); ``None``: the
            parameters' dtype. The input layer always computes in the parameters' dtype (raw observations).
        output_dtype: the compute dtype of the output layer (without ``activate_final``); ``None``, the default,
            is the parameters' dtype (float32), so values, distances and latents come out as float32 numbers
            whatever ``dtype`` is.
    Returns:
        ``[M, B, out]``, or ``[M, E, B, out]`` for an ensemble.
    """
    members = x.shape[0]
    if ensemble:
        x = x.unsqueeze(1).expand(members, ensemble, *x.shape[1:]).reshape(members * ensemble, *x.shape[1:])
    for layer in range(num_layers):
        name = f"{prefix}/{layer}"
        hidden = layer < num_layers - 1 or activate_final
        # The input layer stays in the parameters' dtype: raw observations (positions up to tens of units) would lose
        # the size of one step to bfloat16's spacing (0.125 between 16 and 32) before any product is taken.
        x = linear(params, name, x, ensemble, (dtype if layer else None) if hidden else output_dtype)
        if hidden:
            x = gelu_tanh(x)
            if layer_norm:
                scale = _fold(params[f"{name}/ln_scale"], ensemble).unsqueeze(1)
                shift = _fold(params[f"{name}/ln_bias"], ensemble).unsqueeze(1)
                if scale.dtype != x.dtype:
                    scale, shift = scale.to(x.dtype), shift.to(x.dtype)
                x = torch.addcmul(shift, F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS), scale)
    if ensemble:
        x = x.view(members, ensemble, *x.shape[1:])
    return x
