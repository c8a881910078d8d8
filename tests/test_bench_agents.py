"""``bench/bench_agents.py``'s count of matrix-product FLOPs by dtype (the share a precision runs in bfloat16)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="module")
def bench(load_bench):
    return load_bench("bench_agents")


def test_products_are_counted_as_two_m_k_n_under_their_input_dtype(bench):
    a16, b16 = torch.ones(4, 3, dtype=torch.bfloat16), torch.ones(3, 5, dtype=torch.bfloat16)
    x, w, bias = torch.ones(2, 4), torch.ones(4, 3), torch.ones(3)
    batched, other = torch.ones(2, 3, 4), torch.ones(2, 4, 5)

    def work():
        a16 @ b16  # mm: 2·4·3·5 = 120 in bfloat16
        torch.addmm(bias, x, w)  # 2·2·4·3 = 48
        batched @ other  # bmm: 2 · (2·3·4·5) = 240
        torch.baddbmm(torch.zeros(2, 3, 5), batched, other)  # 240
        x.sum()  # not a product

    assert bench.matmul_flops_by_dtype(work) == {"bfloat16": 120, "float32": 48 + 240 + 240}


def test_a_bfloat16_mlp_runs_only_its_middle_layer_in_bfloat16(bench):
    """The precision rule, counted: 2 members, B 8, input 4, hidden (16, 16), one output — the input layer
    (2·2·8·4·16 = 2048) and the output layer (2·2·8·16·1 = 512) in float32, the hidden product (2·2·8·16·16 = 8192)
    in bfloat16; the backward pass of a product costs twice its forward, in the same dtypes."""
    from gcrl_hpo.agents.nn import mlp, mlp_specs
    from gcrl_hpo.agents.params import ParamLayout

    layout = ParamLayout(mlp_specs("value/v", 4, (16, 16, 1), layer_norm=True))
    params = layout.init([0, 1], "cpu")
    x = torch.randn(2, 8, 4)
    with torch.no_grad():
        forward = bench.matmul_flops_by_dtype(
            lambda: mlp(layout.unpack(params), "value/v", x, 3, True, dtype=torch.bfloat16)
        )
    assert forward == {"float32": 2048 + 512, "bfloat16": 8192}
    leaf = params.clone().requires_grad_(True)
    both = bench.matmul_flops_by_dtype(
        lambda: mlp(layout.unpack(leaf), "value/v", x, 3, True, dtype=torch.bfloat16).sum().backward()
    )
    # backward: ∂W for every layer (the same size as its forward), ∂x for all but the input layer (x needs none)
    assert both == {"float32": 2048 + 512 + 2048 + 2 * 512, "bfloat16": 3 * 8192}
