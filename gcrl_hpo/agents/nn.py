"""Batched networks: every weight has a leading member axis, so M members run as one ``bmm`` per layer.

Shapes: ``M`` members, ``E`` ensemble copies, ``B`` batch rows. An ensemble folds into the member axis for the matrix
products (``[M·E, B, ·]``), so a two-headed critic of M members costs one ``bmm`` of ``M·E`` per layer.

The blocks follow OGBench's: Linear → GELU (tanh approximation) → LayerNorm (eps 1e-6, learnable scale and bias) on
hidden layers, Xavier-uniform weights, zero biases.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence

import torch
import torch.nn.functional as F

from gcrl_hpo.agents.params import ParamSpec

LAYER_NORM_EPS = 1e-6
_GELU_C = 2.0 * math.sqrt(2.0 / math.pi)


def _bf16(x: torch.Tensor) -> torch.Tensor:
    """``x`` rounded to the nearest bfloat16 (ties to even), as float32."""
    return x.to(torch.bfloat16).float()


class _RoundToBfloat16(torch.autograd.Function):
    """``x`` rounded to the nearest bfloat16 (ties to even) but kept in its own dtype; the gradient is rounded alike."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return x.to(torch.bfloat16).to(x.dtype)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return grad.to(torch.bfloat16).to(grad.dtype)


def round_to_bfloat16(x: torch.Tensor) -> torch.Tensor:
    """``x`` with bfloat16's values in float32, forward and backward (see :func:`emulated_bfloat16`)."""
    return _RoundToBfloat16.apply(x)


class _LayerNormBfloat16(torch.autograd.Function):
    """LayerNorm (no affine) of a bfloat16-valued float32 ``x``, as PyTorch's CPU kernel computes it for a bfloat16
    tensor: the output from float32 statistics, rounded to bfloat16; the backward from the mean and 1/σ that the
    kernel saves *in bfloat16*, ``dx = r·(g − mean(g) − x̂·mean(g·x̂))`` with ``x̂ = (x − μ)·r``, rounded to bfloat16."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, eps: float) -> torch.Tensor:
        mean = x.mean(-1, keepdim=True)
        rstd = torch.rsqrt(x.var(-1, unbiased=False, keepdim=True) + eps)
        ctx.save_for_backward(x, _bf16(mean), _bf16(rstd))
        return _bf16(F.layer_norm(x, x.shape[-1:], eps=eps))

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, mean, rstd = ctx.saved_tensors
        normed = (x - mean) * rstd
        dx = rstd * (grad - grad.mean(-1, keepdim=True) - normed * (grad * normed).mean(-1, keepdim=True))
        return _bf16(dx), None


class _AffineBfloat16(torch.autograd.Function):
    """``shift + normed·scale`` of bfloat16-valued float32 tensors (``shift``, ``scale`` ``[M, 1, D]``), as bfloat16's
    ``addcmul`` computes it: one rounding forward; backward, each broadcast product ``g·normed`` is a bfloat16 tensor
    (rounded per element) before its sum over the batch is taken (in float32, then rounded)."""

    @staticmethod
    def forward(ctx, shift: torch.Tensor, normed: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(normed, scale)
        return _bf16(torch.addcmul(shift, normed, scale))

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        normed, scale = ctx.saved_tensors
        grad = _bf16(grad)
        return _bf16(grad.sum(1, keepdim=True)), _bf16(grad * scale), _bf16(_bf16(grad * normed).sum(1, keepdim=True))


_EMULATE_BFLOAT16 = False


@contextlib.contextmanager
def emulated_bfloat16() -> Iterator[None]:
    """Inside the block, an :func:`mlp` asked for bfloat16 hidden layers computes them with float32 kernels and rounds
    to bfloat16 every tensor the real bfloat16 path holds as bfloat16: the cast weights, biases and inputs, the matrix
    product's output (bias added before the one rounding), GELU's, LayerNorm's and the affine output — and, through
    :func:`round_to_bfloat16`'s backward, the gradient of each of them. LayerNorm's backward uses the bfloat16 mean and
    1/σ that PyTorch's CPU kernel saves for a bfloat16 input (its CUDA kernel keeps them in float32).

    For studying bfloat16's numerics on CPUs with no bfloat16 matrix path (AVX2 only), where real bfloat16 runs about
    6× slower than float32 (measured on a 2-core AMD EPYC, GCIQL 256×2, B 256, M 4: 2.4 against 14.9 steps/s). A
    bfloat16 × bfloat16 product is exact in float32, and AMX and CUDA's bfloat16 kernels accumulate in float32, so the
    emulation differs from them only as two float32 summation orders do (tests/agents/test_bf16_emulation.py
    measures it). Only :func:`mlp` is emulated: the agents whose bfloat16 operations all live in their MLPs are
    GCIVL, GCIQL and QRL (CRL's bfloat16 latent products are not). A research tool (``bench/bench_precision.py
    --emulate``); training never enters it by itself.
    """
    global _EMULATE_BFLOAT16
    before, _EMULATE_BFLOAT16 = _EMULATE_BFLOAT16, True
    try:
        yield
    finally:
        _EMULATE_BFLOAT16 = before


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


def _spread(x: torch.Tensor, ensemble: int) -> torch.Tensor:
    """``[M, B, in]`` → ``[M·E, B, in]``: the same input for every ensemble copy (unchanged without an ensemble)."""
    if not ensemble:
        return x
    members = x.shape[0]
    return x.unsqueeze(1).expand(members, ensemble, *x.shape[1:]).reshape(members * ensemble, *x.shape[1:])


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
    if dtype is torch.bfloat16 and _EMULATE_BFLOAT16:
        return _mlp_emulated(params, prefix, x, num_layers, layer_norm, ensemble, activate_final, output_dtype)
    members, x = x.shape[0], _spread(x, ensemble)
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


def _mlp_emulated(
    params: dict[str, torch.Tensor],
    prefix: str,
    x: torch.Tensor,
    num_layers: int,
    layer_norm: bool,
    ensemble: int,
    activate_final: bool,
    output_dtype: torch.dtype | None,
) -> torch.Tensor:
    """:func:`mlp` with bfloat16 hidden layers after the first, emulated in float32 (:func:`emulated_bfloat16`)."""
    r = round_to_bfloat16
    members, x = x.shape[0], _spread(x, ensemble)
    for layer in range(num_layers):
        name = f"{prefix}/{layer}"
        hidden = layer < num_layers - 1 or activate_final
        low = (layer > 0) if hidden else output_dtype is torch.bfloat16
        if low:
            weight = r(_fold(params[f"{name}/w"], ensemble))
            bias = r(_fold(params[f"{name}/b"], ensemble))
            x = r(torch.baddbmm(bias.unsqueeze(1), r(x.float()), weight))
        else:  # a float32 layer (a bfloat16-valued input is exactly the real path's cast to float32)
            x = linear(params, name, x.float(), ensemble)
        if hidden:
            x = gelu_tanh(x)
            if low:
                x = r(x)
            if layer_norm:
                scale = _fold(params[f"{name}/ln_scale"], ensemble).unsqueeze(1)
                shift = _fold(params[f"{name}/ln_bias"], ensemble).unsqueeze(1)
                if low:
                    normed = _LayerNormBfloat16.apply(x, LAYER_NORM_EPS)
                    x = _AffineBfloat16.apply(r(shift), normed, r(scale))
                else:
                    x = torch.addcmul(shift, F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS), scale)
    if ensemble:
        x = x.view(members, ensemble, *x.shape[1:])
    return x
