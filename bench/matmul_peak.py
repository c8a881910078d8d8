"""This machine's matrix-product peak, as ``bench/bench_agents.py`` measures it: the GFLOP/s of :data:`PEAK_SHAPES`
products in a dtype, the best of several timings."""

from __future__ import annotations

import time

#: The products the peak is timed on, (m, k, n): the classic 2048² square and the networks' own hidden layer at
#: OGBench's default size (a 1024 × 512 minibatch times a 512 × 512 weight).
PEAK_SHAPES: tuple[tuple[int, int, int], ...] = ((2048, 2048, 2048), (1024, 512, 512))


def matmul_rates(device: str, dtype: str = "float32", repeats: int = 7) -> dict[tuple[int, int, int], float]:
    """GFLOP/s of each :data:`PEAK_SHAPES` product in ``dtype``: the best of ``repeats`` timings of 4 products (a
    machine's speed drifts, and the best is the least disturbed)."""
    import torch

    rates = {}
    for m, k, n in PEAK_SHAPES:
        a = torch.randn(m, k, device=device, dtype=getattr(torch, dtype))
        b = torch.randn(k, n, device=device, dtype=getattr(torch, dtype))
        a @ b  # warm-up
        best = float("inf")
        for _ in range(repeats):
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            start = time.perf_counter()
            for _ in range(4):
                a @ b
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            best = min(best, (time.perf_counter() - start) / 4)
        rates[(m, k, n)] = 2 * m * k * n / best / 1e9
    return rates


def matmul_peak_gflops(device: str, dtype: str = "float32") -> float:
    """This machine's matmul peak in ``dtype``: the fastest of :func:`matmul_rates`' shapes."""
    return max(matmul_rates(device, dtype).values())


def report_peaks(device: str) -> tuple[float, float, float]:
    """Times :func:`matmul_rates` in float32 and bfloat16 and prints them and the peaks; returns the float32 and
    bfloat16 peaks and the float32 rate of the first :data:`PEAK_SHAPES` product (the JAX reference's base)."""
    rates = {dtype: matmul_rates(device, dtype) for dtype in ("float32", "bfloat16")}
    peak, peak_bf16 = (max(rates[dtype].values()) for dtype in ("float32", "bfloat16"))
    shapes = "; ".join(
        f"{m}×{k}·{k}×{n}: float32 {rates['float32'][(m, k, n)]:.0f}, bfloat16 {rates['bfloat16'][(m, k, n)]:.0f}"
        for m, k, n in PEAK_SHAPES
    )
    print(f"matmul GFLOP/s on {device}, best of 7: {shapes}")
    print(f"peak (the faster shape): float32 {peak:.1f}, bfloat16 {peak_bf16:.1f} GFLOP/s ({peak_bf16 / peak:.2f}×)")
    return peak, peak_bf16, rates["float32"][PEAK_SHAPES[0]]
