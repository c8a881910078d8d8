"""The batched core every agent stands on: flat parameter layout, batched MLPs, per-member Adam, the AWR loss."""

from __future__ import annotations

import math

import pytest
import torch
from agent_reference import ref_mlp

from gcrl_hpo.agents.awr import awr_weights, gaussian_log_prob
from gcrl_hpo.agents.nn import mlp, mlp_specs
from gcrl_hpo.agents.optim import AdamState, BatchedAdam
from gcrl_hpo.agents.params import ParamLayout, ParamSpec


def test_layout_groups_views_and_per_member_init():
    layout = ParamLayout(
        [ParamSpec("a/w", (3, 4)), ParamSpec("a/b", (4,), init="zeros"), ParamSpec("b/s", (2,), "ones")]
    )
    assert layout.total == 18 and layout.groups == {"a": (0, 16), "b": (16, 18)}
    flat = layout.init([1, 2, 1])
    assert torch.equal(flat[0], flat[2]) and not torch.equal(flat[0], flat[1])
    assert torch.equal(layout.init([2])[0], flat[1]), "a member's init must not depend on the others"
    views = layout.unpack(flat)
    assert views["a/w"].shape == (3, 3, 4) and torch.all(views["a/b"] == 0) and torch.all(views["b/s"] == 1)
    bound = math.sqrt(6 / 7)
    assert views["a/w"].abs().max() <= bound and views["a/w"].abs().max() > 0.5 * bound
    with pytest.raises(ValueError, match="not contiguous"):
        ParamLayout([ParamSpec("a/x", (1, 1)), ParamSpec("b/x", (1, 1)), ParamSpec("a/y", (1, 1))])


def test_batched_mlp_matches_a_plain_torch_mlp_per_member_and_ensemble_copy():
    torch.manual_seed(0)
    specs = mlp_specs("v", 5, (7, 6, 1), layer_norm=True, ensemble=2)
    layout = ParamLayout(specs)
    flat = layout.init([0, 1, 2]) + 0.1 * torch.randn(3, layout.total)  # non-trivial LN scales and biases
    params = layout.unpack(flat)
    x = torch.randn(3, 4, 5)
    out = mlp(params, "v", x, num_layers=3, layer_norm=True, ensemble=2)
    assert out.shape == (3, 2, 4, 1)
    for m in range(3):
        member = {k: v[m] for k, v in params.items()}
        for e in range(2):
            h = ref_mlp(member, "v", x[m], num_layers=3, layer_norm=True, head=e)  # plain Linear → GELU → LN loop
            torch.testing.assert_close(out[m, e], h, rtol=1e-5, atol=1e-6)


def test_batched_adam_equals_torch_adam_per_member_and_skips_inactive():
    torch.manual_seed(0)
    lrs = [1e-2, 3e-4, 1e-1]
    params = torch.randn(3, 10)
    references = [torch.nn.Parameter(params[m].clone()) for m in range(3)]
    optimizers = [
        torch.optim.Adam([p], lr=lr, betas=(0.9, 0.999), eps=1e-8) for p, lr in zip(references, lrs, strict=True)
    ]
    adam = BatchedAdam(torch.tensor(lrs))
    state = AdamState.zeros_like(params)
    active = torch.tensor([True, True, False])
    frozen = params[2].clone()
    for _ in range(5):
        grads = torch.randn(3, 10)
        grads[2] = float("nan")  # an inactive member's NaN gradient must not touch anything
        adam.step(params, grads, state, active)
        for m in range(2):
            references[m].grad = grads[m].clone()
            optimizers[m].step()
    for m in range(2):
        torch.testing.assert_close(params[m], references[m].detach(), rtol=1e-6, atol=1e-7)
    assert torch.equal(params[2], frozen)
    assert state.count.tolist() == [5, 5, 0]
    assert torch.all(state.exp_avg[2] == 0) and torch.all(state.exp_avg_sq[2] == 0)


def _whole_tensor_adam(adam, params, grads, state, active):
    """The update as one pass per operation over the whole [M, P] tensors (the arithmetic BatchedAdam had before it
    worked in cache-sized blocks)."""
    mask = active.to(params.dtype).unsqueeze(1)
    grads = torch.where(active.unsqueeze(1), grads, 0.0)
    state.exp_avg.add_(mask * (1 - adam.beta1) * (grads - state.exp_avg))
    state.exp_avg_sq.add_(mask * (1 - adam.beta2) * (grads * grads - state.exp_avg_sq))
    state.count.add_(active.to(torch.int64))
    count = state.count.clamp(min=1).to(params.dtype)
    step_size = (adam.learning_rates * active.to(params.dtype) / (1 - adam.beta1**count)).unsqueeze(1)
    denom = (state.exp_avg_sq / (1 - adam.beta2**count).unsqueeze(1)).sqrt_().add_(adam.eps)
    params.addcdiv_(state.exp_avg * step_size, denom, value=-1.0)


def test_the_blocked_cpu_update_is_bit_identical_to_the_whole_tensor_one():
    from gcrl_hpo.agents.optim import CPU_BLOCK_ELEMENTS

    torch.manual_seed(1)
    members, width = 3, CPU_BLOCK_ELEMENTS // 3 * 2 + 17  # two whole blocks and a ragged third
    adam = BatchedAdam(torch.tensor([1e-2, 3e-4, 1e-3]))
    blocked = torch.randn(members, width)
    whole = blocked.clone()
    state_b, state_w = AdamState.zeros_like(blocked), AdamState.zeros_like(whole)
    active = torch.tensor([True, False, True])
    for _ in range(4):
        grads = torch.randn(members, width) * 10
        grads[1] = float("nan")
        adam.step(blocked, grads, state_b, active)
        _whole_tensor_adam(adam, whole, grads, state_w, active)
    assert torch.equal(blocked, whole)
    assert torch.equal(state_b.exp_avg, state_w.exp_avg) and torch.equal(state_b.exp_avg_sq, state_w.exp_avg_sq)
    assert torch.equal(state_b.count, state_w.count)


def test_awr_weights_and_clipping_by_hand():
    advantages = torch.tensor([[0.0, 0.5, -1.0, 2.0]])
    weights = awr_weights(advantages, torch.tensor([3.0]), w_max=100.0)
    expected = [1.0, math.exp(1.5), math.exp(-3.0), 100.0]  # exp(6) = 403 is clipped to w_max
    torch.testing.assert_close(weights, torch.tensor([expected]))
    assert torch.all(awr_weights(advantages, torch.tensor([0.0]), 100.0) == 1.0), "α = 0 is behaviour cloning"


def test_gaussian_log_prob_by_hand():
    mean = torch.tensor([[[0.0, 1.0]]])
    actions = torch.tensor([[[1.0, 1.0]]])
    torch.testing.assert_close(gaussian_log_prob(mean, actions), torch.tensor([[-0.5 - math.log(2 * math.pi)]]))


@pytest.mark.slow
def test_the_compiled_gelu_is_the_tanh_gelu_forward_and_backward():
    from gcrl_hpo.agents.nn import gelu_tanh

    x = torch.linspace(-8, 8, 4001, dtype=torch.float32).requires_grad_(True)
    compiled = torch.compile(gelu_tanh)
    y = compiled(x)
    (grad,) = torch.autograd.grad(y.sum(), x)
    x_ref = x.detach().double().requires_grad_(True)
    y_ref = torch.nn.functional.gelu(x_ref, approximate="tanh")
    (grad_ref,) = torch.autograd.grad(y_ref.sum(), x_ref)
    torch.testing.assert_close(y.double(), y_ref, rtol=1e-6, atol=2e-6)
    torch.testing.assert_close(grad.double(), grad_ref, rtol=1e-5, atol=2e-6)
    assert torch.equal(gelu_tanh(x.detach()), torch.nn.functional.gelu(x.detach(), approximate="tanh"))  # eager
