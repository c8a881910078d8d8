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


@pytest.fixture(scope="module")
def profiler(load_bench):
    return load_bench("step_profile")


def test_each_operator_goes_to_the_category_of_its_region(profiler):
    fb, update, sample = ["step/forward_backward"], ["step/update"], ["step/sample"]
    assert profiler.category_of("aten::addmm", ["aten::linear", *fb]) == "matrix products"
    assert profiler.category_of("aten::gelu", fb) == "elementwise / normalisation"
    assert profiler.category_of("aten::copy_", ["aten::_to_copy", "aten::to", *fb]) == "casts"
    assert profiler.category_of("aten::copy_", ["aten::clone", *fb]) == "elementwise / normalisation"
    assert profiler.category_of("aten::lerp_", update) == "target update"
    assert profiler.category_of("aten::mul_", update) == "optimiser"
    assert profiler.category_of("aten::mm", update) == "optimiser"  # the region decides first
    assert profiler.category_of("aten::index", ["aten::something", *sample]) == "sampling"
    assert profiler.category_of("aten::mm", []) is None  # outside the step
    assert profiler.category_of("step/update", []) is None


def test_a_profiled_step_splits_its_wall_time_over_the_categories(profiler):
    from torch.profiler import record_function

    a, b, target = torch.randn(256, 256), torch.randn(256, 256), torch.zeros(256, 256)

    def step():
        with record_function("step/sample"):
            a[torch.randint(0, 256, (256,))]
        with record_function("step/forward_backward"):
            torch.nn.functional.gelu(a @ b).to(torch.bfloat16)
        with record_function("step/update"):
            target.lerp_(a, 0.01)
            b.mul_(1.0)

    result = profiler.profile_step(step, steps=3)
    parts = [result[name] for name in profiler.CATEGORIES]
    assert sum(parts) == pytest.approx(result["total"])
    for name in ("matrix products", "elementwise / normalisation", "casts", "target update", "optimiser", "sampling"):
        assert result[name] > 0, name
