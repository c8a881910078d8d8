"""SAC (the ant expert's learner) against hand-written formulas, on small random inputs where mistakes show."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from gcrl_hpo.agents.registry import AGENTS
from gcrl_hpo.agents.sac import BATCH_KEYS, SAC, SACConfig, squashed_gaussian

OBS, ACT, BATCH = 3, 2, 5
CONFIG = SACConfig(actor_hidden=(4, 6), critic_hidden=(5,), discount=0.9, target_entropy_multiplier=0.5)


def random_params(agent: SAC, members: int, seed: int = 0) -> torch.Tensor:
    """Initial parameters plus noise, so that biases, heads and log α are all non-trivial ([M, P], float64)."""
    generator = torch.Generator().manual_seed(seed)
    flat = agent.layout.init(list(range(members))).double()
    return flat + 0.3 * torch.randn(flat.shape, generator=generator, dtype=torch.float64)


def random_batch(members: int, seed: int = 1) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)

    def normal(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator, dtype=torch.float64)

    return {
        "observations": normal(members, BATCH, OBS),
        "actions": torch.tanh(normal(members, BATCH, ACT)),
        "rewards": normal(members, BATCH),
        "masks": (torch.rand(members, BATCH, generator=generator) > 0.3).double(),
        "next_observations": normal(members, BATCH, OBS),
        "actor_noise": normal(members, BATCH, ACT),
        "next_actor_noise": normal(members, BATCH, ACT),
    }


# ---- hand-written reference: one member, plain matrices -----------------------------------------------------------


def gelu(x: torch.Tensor) -> torch.Tensor:
    return 0.5 * x * (1 + torch.tanh(math.sqrt(2 / math.pi) * (x + 0.044715 * x**3)))


def ref_q(views: dict[str, torch.Tensor], head: int, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Q_head(s, a) of one member: [B, obs], [B, act] → [B] (critic (5,) → 1, GELU, no LayerNorm)."""
    h = gelu(torch.cat([s, a], -1) @ views["critic/q/0/w"][head] + views["critic/q/0/b"][head])
    return (h @ views["critic/q/1/w"][head] + views["critic/q/1/b"][head])[:, 0]


def ref_policy(views: dict[str, torch.Tensor], s: torch.Tensor, eps: torch.Tensor):
    """(action, log π(action | s)) with the change of variables written out: log N(u) − Σ log(1 − tanh(u)²)."""
    h = gelu(s @ views["actor/trunk/0/w"] + views["actor/trunk/0/b"])
    h = gelu(h @ views["actor/trunk/1/w"] + views["actor/trunk/1/b"])
    mu = h @ views["actor/mean/w"] + views["actor/mean/b"]
    log_std = (h @ views["actor/log_std/w"] + views["actor/log_std/b"]).clamp(-5.0, 2.0)
    std = log_std.exp()
    u = mu + std * eps
    log_normal = (-((u - mu) ** 2) / (2 * std**2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    return torch.tanh(u), log_normal - torch.log(1 - torch.tanh(u) ** 2).sum(-1)


def ref_actor_loss(views, batch, m: int) -> torch.Tensor:
    """mean(α·log π(ã|s) − min_i Q_i(s, ã)) for member m, ã = tanh(μ + σε)."""
    member = {k: v[m] for k, v in views.items()}
    s = batch["observations"][m]
    alpha = member["alpha/log_alpha"][0].exp()
    a_pi, logp = ref_policy(member, s, batch["actor_noise"][m])
    q_pi = torch.minimum(ref_q(member, 0, s, a_pi), ref_q(member, 1, s, a_pi))
    return (logp * alpha - q_pi).mean()


def ref_losses(views, target_views, batch, m: int) -> dict[str, torch.Tensor]:
    """SAC's three losses for member m, as OGBench's sac.py writes them."""
    s, a, s2 = batch["observations"][m], batch["actions"][m], batch["next_observations"][m]
    r, mask = batch["rewards"][m], batch["masks"][m]
    member = {k: v[m] for k, v in views.items()}
    target = {k: v[m] for k, v in target_views.items()}
    alpha = member["alpha/log_alpha"][0].exp()
    a2, logp2 = ref_policy(member, s2, batch["next_actor_noise"][m])
    next_q = torch.minimum(ref_q(target, 0, s2, a2), ref_q(target, 1, s2, a2))
    y = r + 0.9 * mask * next_q - 0.9 * mask * logp2 * alpha  # the entropy term inside the target
    critic = ((ref_q(member, 0, s, a) - y) ** 2 + (ref_q(member, 1, s, a) - y) ** 2).sum() / (2 * BATCH)
    _, logp = ref_policy(member, s, batch["actor_noise"][m])
    entropy = -logp.mean()
    temperature = alpha * (entropy - (-0.5 * ACT))
    return {"critic": critic, "actor": ref_actor_loss(views, batch, m), "alpha": temperature, "entropy": entropy}


# ---- tests ------------------------------------------------------------------------------------------------------


def test_tanh_log_prob_correction_matches_the_change_of_variables():
    generator = torch.Generator().manual_seed(0)
    mean = torch.randn(4, 3, generator=generator, dtype=torch.float64) * 2
    log_std = torch.randn(4, 3, generator=generator, dtype=torch.float64) * 0.5
    noise = torch.randn(4, 3, generator=generator, dtype=torch.float64)
    action, log_prob = squashed_gaussian(mean, log_std, noise)
    u = mean + log_std.exp() * noise
    gaussian = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1)
    expected = gaussian - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
    torch.testing.assert_close(action, torch.tanh(u))
    torch.testing.assert_close(log_prob, expected, rtol=1e-10, atol=1e-10)
    assert (gaussian - log_prob).abs().min() > 1e-2, "the correction must change the number"
    # Stable where tanh saturates (1 − tanh² underflows to 0 in float32; the softplus form does not).
    _, far = squashed_gaussian(torch.tensor([[20.0]]), torch.tensor([[-5.0]]), torch.tensor([[0.0]]))
    assert torch.isfinite(far).all()


def test_losses_equal_the_hand_written_formulas():
    agent = SAC(CONFIG, OBS, ACT)
    flat = random_params(agent, 2)
    target_flat = flat[:, agent.layout.group_slice("critic")] + 0.1  # a target that differs from the critic
    batch = random_batch(2)
    assert set(batch) == set(BATCH_KEYS)
    views, target_views = agent.layout.unpack(flat), agent.target_layout.unpack(target_flat)
    loss, info = agent.losses(views, target_views, batch)
    for m in range(2):
        ref = ref_losses(views, target_views, batch, m)
        torch.testing.assert_close(info["critic/loss"][m], ref["critic"], rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(info["actor/loss"][m], ref["actor"], rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(info["alpha/loss"][m], ref["alpha"], rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(info["actor/entropy"][m], ref["entropy"], rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(loss[m], ref["critic"] + ref["actor"] + ref["alpha"], rtol=1e-9, atol=1e-9)
    assert agent.target_entropy == -1.0


def test_each_loss_moves_only_its_own_group():
    """Critic: only the critic loss (the target has no gradient). Actor: only through ã (α and Q held fixed).
    log α: d/dlog α [α·(H − H̄)] = α·(H − H̄), OGBench's parameterisation (not (H − H̄) of a loss in log α)."""
    agent = SAC(CONFIG, OBS, ACT)
    flat = random_params(agent, 1).requires_grad_(True)
    target_flat = flat.detach()[:, agent.layout.group_slice("critic")] - 0.2
    batch = random_batch(1)
    loss, _ = agent.losses(agent.layout.unpack(flat), agent.target_layout.unpack(target_flat), batch)
    (grad,) = torch.autograd.grad(loss.sum(), flat)

    ref_flat = flat.detach().clone().requires_grad_(True)
    ref = ref_losses(agent.layout.unpack(ref_flat), agent.target_layout.unpack(target_flat), batch, 0)
    (critic_grad,) = torch.autograd.grad(ref["critic"], ref_flat, retain_graph=True)
    critic = agent.layout.group_slice("critic")
    torch.testing.assert_close(grad[:, critic], critic_grad[:, critic], rtol=1e-9, atol=1e-9)

    actor = agent.layout.group_slice("actor")
    actor_part = flat.detach()[:, actor].clone().requires_grad_(True)
    frozen_views = agent.layout.unpack(flat.detach())  # critic and α held fixed
    frozen_views.update(agent.actor_layout.unpack(actor_part))
    (actor_grad,) = torch.autograd.grad(ref_actor_loss(frozen_views, batch, 0), actor_part)
    torch.testing.assert_close(grad[:, actor], actor_grad, rtol=1e-9, atol=1e-9)

    alpha = ref["alpha"].detach() / (ref["entropy"].detach() + 0.5 * ACT)
    expected = alpha * (ref["entropy"].detach() + 0.5 * ACT)
    torch.testing.assert_close(grad[0, agent.layout.group_slice("alpha")][0], expected, rtol=1e-9, atol=1e-9)


def test_a_member_alone_equals_the_member_in_a_batch_of_three():
    agent = SAC(CONFIG, OBS, ACT)
    flat3 = random_params(agent, 3).float().requires_grad_(True)
    target3 = flat3.detach()[:, agent.layout.group_slice("critic")] * 0.9
    batch3 = {k: v.float() for k, v in random_batch(3).items()}
    loss3, info3 = agent.losses(agent.layout.unpack(flat3), agent.target_layout.unpack(target3), batch3)
    (grad3,) = torch.autograd.grad(loss3.sum(), flat3)

    flat1 = flat3.detach()[1:2].clone().requires_grad_(True)
    batch1 = {k: v[1:2] for k, v in batch3.items()}
    loss1, info1 = agent.losses(agent.layout.unpack(flat1), agent.target_layout.unpack(target3[1:2]), batch1)
    (grad1,) = torch.autograd.grad(loss1.sum(), flat1)
    torch.testing.assert_close(loss1[0], loss3[1], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad1[0], grad3[1], rtol=1e-5, atol=1e-6)
    for key in info1:
        torch.testing.assert_close(info1[key][0], info3[key][1], rtol=1e-5, atol=1e-6)


def test_actor_heads_init_clipping_and_deterministic_action():
    agent = SAC(SACConfig(actor_hidden=(64, 64)), 29, 8)
    views = agent.layout.unpack(agent.layout.init([0]))
    bound = 0.1 * math.sqrt(6 / (64 + 8))  # variance scaling 0.01, fan_avg, uniform
    for head in ("mean", "log_std"):
        weight = views[f"actor/{head}/w"]
        assert weight.abs().max() <= bound and weight.abs().max() > 0.8 * bound
    assert views["alpha/log_alpha"].item() == 0.0  # α starts at 1
    assert views["critic/q/0/w"].shape == (1, 2, 37, 256)  # two critics on [s, a], 256 wide
    assert not any("ln_scale" in name for name in views)  # no LayerNorm by default

    obs = torch.randn(1, 4, 29)
    big = {k: v.clone() for k, v in views.items()}
    big["actor/log_std/b"] = torch.full_like(big["actor/log_std/b"], 9.0)
    _, log_std = agent.actor_distribution(big, obs)
    assert torch.all(log_std == 2.0)
    big["actor/log_std/b"] = torch.full_like(big["actor/log_std/b"], -9.0)
    _, log_std = agent.actor_distribution(big, obs)
    assert torch.all(log_std == -5.0)
    mean, _ = agent.actor_distribution(views, obs)
    torch.testing.assert_close(agent.deterministic_actions(views, obs), torch.tanh(mean))


def test_config_round_trip_and_errors_name_the_field():
    config = SACConfig(actor_hidden=[32, 32], learning_rate=3e-4)
    assert SACConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="tau"):
        SACConfig(tau=0.0)
    with pytest.raises(ValueError, match="unknown SAC config field"):
        SACConfig.from_dict({"lr": 1e-4})


def test_sac_is_not_a_goal_conditioned_agent():
    assert "sac" not in AGENTS


def test_softplus_form_is_log_one_minus_tanh_squared():
    u = torch.linspace(-3, 3, 13, dtype=torch.float64)
    torch.testing.assert_close(2 * (math.log(2) - u - F.softplus(-2 * u)), torch.log(1 - torch.tanh(u) ** 2))
