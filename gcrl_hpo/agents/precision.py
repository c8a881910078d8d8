"""Training precision: ``float32``, ``bfloat16`` (mixed) or ``tf32``.

What each one computes (the agents' docstrings say which of their ops fall where):

* ``float32``: everything in float32, matrix products in full float32 on every device.
* ``bfloat16``: the hidden layers of every MLP after the first — their matrix products, GELU and the LayerNorm affine
  output — run in bfloat16 (8-bit mantissa, float32's exponent range). Everything that carries a value the algorithm
  compares or accumulates stays in float32: the master parameters, their gradients and Adam's moments; the **input layer
  of every network**, which sees the raw observations (a position of 20 has a bfloat16 spacing of 0.125, more than one
  step of the agent, and V(s') − V(s) is an advantage); the **output layer of every network** (value and critic heads,
  QRL's IQE latent, the actor's mean head), so V, Q, distances and action means are float32 numbers (GCIQL's critic is
  bfloat16 inside like every network; :mod:`gcrl_hpo.agents.gciql` says what that was measured against); LayerNorm's
  mean and variance (PyTorch's kernels accumulate them in float32 for bfloat16 inputs); targets, expectile and AWR
  weights, IQE's sort and softplus terms, the contrastive logits' softplus and all loss reductions. Why the output
  layers: a value near −100 (γ = 0.99, rewards −1) rounded to bfloat16 moves in steps of 0.5, the size of the one-step
  value differences that AWR weighs, so a bfloat16 head turns the advantage into rounding noise
  (bench/bench_precision.py measures it).
* ``tf32``: float32 tensors; on CUDA the float32 matrix products may use TF32 tensor cores (10-bit mantissa inputs,
  float32 accumulation). Elsewhere it is float32.

The precision is part of a landscape's identity: it changes the numbers a trial produces.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Iterator

import torch

from gcrl_hpo.agents.config import check_precision


class PrecisionWarning(UserWarning):
    """A precision that runs, and learns as specified, but has no fast hardware path on this device."""


def compute_dtype(precision: str) -> torch.dtype | None:
    """The dtype of the hidden layers' matrix products and activations: bfloat16, or ``None`` (the parameters' own
    dtype, float32) for float32 and TF32."""
    return torch.bfloat16 if check_precision(precision) == "bfloat16" else None


@contextlib.contextmanager
def matmul_precision(precision: str, device: torch.device | str) -> Iterator[None]:
    """Allow TF32 float32 matrix products on CUDA inside the block when ``precision == "tf32"``; restores the flags.

    Everywhere else (other precisions, other devices) the float32 products stay full float32: the block sets
    ``allow_tf32`` off for its duration, so another library's global setting cannot leak into a float32 run.
    """
    device = torch.device(device)
    if device.type != "cuda":
        yield
        return
    allow = check_precision(precision) == "tf32"
    matmul, cudnn = torch.backends.cuda.matmul, torch.backends.cudnn
    before = (matmul.allow_tf32, cudnn.allow_tf32)
    matmul.allow_tf32 = allow
    cudnn.allow_tf32 = allow
    try:
        yield
    finally:
        matmul.allow_tf32, cudnn.allow_tf32 = before


def bfloat16_hardware(device: torch.device | str) -> bool:
    """Whether ``device`` has a bfloat16 matrix-product path: a CUDA GPU that supports bfloat16, or a CPU with
    AMX-BF16 or AVX512-BF16 (``torch.cpu.get_capabilities()``). Without one, PyTorch's CPU bfloat16 products fall back
    to a generic kernel (measured on a 2-core AVX2 AMD EPYC: GCIQL 256×2, B 256, M 4 ran 2.4 bfloat16 steps/s against
    14.9 in float32)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return True
    capabilities = torch.cpu.get_capabilities()
    return bool(capabilities.get("amx_bf16") or capabilities.get("avx512_bf16"))


def warn_if_slow(precision: str, device: torch.device | str) -> None:
    """Warn (once per process and device kind) when ``precision`` is bfloat16 on a device with no bfloat16 matrix
    path: the run is valid and its numbers are bfloat16's, but it is several times slower than float32 there."""
    if check_precision(precision) == "bfloat16" and not bfloat16_hardware(device):
        _warn_slow_bfloat16(torch.device(device).type)


@functools.cache
def _warn_slow_bfloat16(device_type: str) -> None:
    if device_type == "cpu":
        where = torch.cpu.get_capabilities().get("cpu_name", "this CPU")
        missing = "no AMX-BF16 or AVX512-BF16"
    else:
        where, missing = device_type, "no bfloat16 support"
    warnings.warn(
        f"precision bfloat16 on {where}, which has no bfloat16 matrix path ({missing}): training "
        "computes bfloat16's numbers but runs several times slower than float32 (about 6x for GCIQL 256x2 on an AVX2 "
        'CPU). For speed on this machine use precision = "float32"; bfloat16 pays on AMX CPUs and GPUs.',
        PrecisionWarning,
        stacklevel=4,
    )
