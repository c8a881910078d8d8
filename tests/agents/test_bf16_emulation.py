"""bfloat16 emulated on float32 kernels (``gcrl_hpo.agents.nn.emulated_bfloat16``) against PyTorch's real bfloat16.

The emulation is a research tool for CPUs without a bfloat16 matrix path: it must reproduce what the real bfloat16
path computes (forward and backward) far more closely than float32 does, or a learning study run with it says
nothing about bfloat16.
"""

from __future__ import annotations

import pytest
import torch

from gcrl_hpo.agents.nn import emulated_bfloat16, mlp, mlp_specs, round_to_bfloat16
from gcrl_hpo.agents.registry import agent_class, make_agent
from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.training.train import Member, MemberTrainer


def test_round_to_bfloat16_rounds_to_nearest_even_forward_and_backward():
    # bfloat16 keeps 7 explicit mantissa bits: the spacing just above 1 is 2⁻⁷.
    x = torch.tensor([1 + 2**-8, 1 + 3 * 2**-8, 1 + 2**-7 + 2**-10, -(1 + 2**-8)], requires_grad=True)
    expected = torch.tensor([1.0, 1 + 2**-6, 1 + 2**-7, -1.0])  # ties go to the even mantissa
    y = round_to_bfloat16(x)
    assert y.dtype == torch.float32
    assert torch.equal(y, expected)
    y.backward(torch.tensor([1 + 2**-8, 3 + 2**-7, 0.5, 1 + 3 * 2**-8]))
    assert torch.equal(x.grad, torch.tensor([1.0, 3.0, 0.5, 1 + 2**-6]))


def _network(layer_norm: bool, activate_final: bool, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    members, ensemble, dims = 3, (2 if layer_norm else 0), ((48, 48, 48, 1) if layer_norm else (48, 48, 48))
    params = {}
    for spec in mlp_specs("net", 10, dims, layer_norm, ensemble=ensemble, activate_final=activate_final):
        value = torch.randn(members, *spec.shape, generator=generator) * (0.3 if spec.name.endswith("/w") else 0.1)
        params[spec.name] = (value + 1 if spec.name.endswith("ln_scale") else value).requires_grad_()
    x = torch.randn(members, 32, 10, generator=generator) * 5
    kwargs = dict(num_layers=len(dims), layer_norm=layer_norm, ensemble=ensemble, activate_final=activate_final)
    return params, x, kwargs


def _forward_backward(params, x, kwargs, dtype, emulate: bool):
    for p in params.values():
        p.grad = None
    if emulate:
        with emulated_bfloat16():
            y = mlp(params, "net", x, dtype=dtype, **kwargs)
    else:
        y = mlp(params, "net", x, dtype=dtype, **kwargs)
    y.float().square().mean().backward()
    return y.detach().float(), {name: p.grad.clone() for name, p in params.items()}


@pytest.mark.parametrize(
    "layer_norm, activate_final", [(True, False), (False, True)], ids=["value-net-with-layernorm", "actor-trunk"]
)
def test_emulated_mlp_matches_real_bfloat16_far_closer_than_float32(layer_norm, activate_final):
    params, x, kwargs = _network(layer_norm, activate_final)
    y32, g32 = _forward_backward(params, x, kwargs, None, emulate=False)
    y16, g16 = _forward_backward(params, x, kwargs, torch.bfloat16, emulate=False)
    yem, gem = _forward_backward(params, x, kwargs, torch.bfloat16, emulate=True)
    assert yem.dtype == torch.float32
    # Forward: all but a few elements are the same number (a float32 summation order can flip a bfloat16 rounding).
    assert (yem == y16).float().mean() > 0.98
    assert (yem - y16).norm() < 0.05 * (y32 - y16).norm()
    # Backward, every parameter: the emulation's gradient is within a fifth of float32's distance from bfloat16's.
    # Measured on an AVX2 CPU: bit-identical, forward and backward. Without LayerNorm's bfloat16 statistics (PyTorch's
    # CPU kernel saves μ and 1/σ in bfloat16) and the per-element rounding of the affine's broadcast products, some
    # layers' gradients were as far from bfloat16's as float32's were.
    for name in g16:
        assert (gem[name] - g16[name]).norm() < 0.2 * (g32[name] - g16[name]).norm(), name


def test_outside_the_block_bfloat16_is_real_and_the_flag_is_restored_after_an_error():
    params, x, kwargs = _network(False, True)
    assert mlp(params, "net", x, dtype=torch.bfloat16, **kwargs).dtype == torch.bfloat16
    with pytest.raises(RuntimeError, match="boom"), emulated_bfloat16():
        assert mlp(params, "net", x, dtype=torch.bfloat16, **kwargs).dtype == torch.float32
        raise RuntimeError("boom")
    assert mlp(params, "net", x, dtype=torch.bfloat16, **kwargs).dtype == torch.bfloat16
    # float32 networks are untouched inside the block
    with emulated_bfloat16():
        inside = mlp(params, "net", x, **kwargs)
    assert torch.equal(inside, mlp(params, "net", x, **kwargs))


@pytest.mark.parametrize("agent_name", ["gciql", "gcivl"])
def test_emulated_training_follows_real_bfloat16(agent_name, dataset_dir):
    data = load_offline_data("pointmaze-medium-navigate-v0", str(dataset_dir))
    config = (
        agent_class(agent_name).default_config().replace(actor_hidden=(64,) * 3, value_hidden=(64,) * 3, batch_size=64)
    )
    agent = make_agent(agent_name, config, data.train.obs_dim, data.train.action_dim)
    final = {}
    for tag, precision in (("float32", "float32"), ("bfloat16", "bfloat16"), ("emulated", "bfloat16")):
        trainer = MemberTrainer(agent, data.train, [Member(s, s, 3e-4, 3.0) for s in range(2)], precision=precision)
        for _ in range(20):
            if tag == "emulated":
                with emulated_bfloat16():
                    trainer.step()
            else:
                trainer.step()
        final[tag] = trainer.state.params.clone()
    bf16_effect = (final["float32"] - final["bfloat16"]).norm()
    assert bf16_effect > 0
    assert (final["emulated"] - final["bfloat16"]).norm() < 0.25 * bf16_effect
