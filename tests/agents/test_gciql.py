"""GCIQL (spec §1, §9): loss formulas against a plain re-implementation, gradient isolation, member independence,
parameter counts, and a short training run."""

from __future__ import annotations

import math

import torch
from agent_reference import agent_grad, assert_member_independence, ref_actor_loss, ref_mlp, train_smoke
from agent_reference import random_batch as shared_random_batch

from gcrl_hpo.agents.gciql import GCIQL
from gcrl_hpo.agents.registry import AGENTS, make_agent

OBS, ACT, BATCH = 5, 3, 12
CONFIG = GCIQL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=16)


# ---------------------------------------------------------------- independent reference


def ref_q_heads(views, s, g, a, layers):
    x = torch.cat([s, g, a], -1)
    return [ref_mlp(views, "critic/q", x, layers, head=e)[:, 0] for e in range(2)]


def ref_value(views, s, g, layers):
    return ref_mlp(views, "value/v", torch.cat([s, g], -1), layers)[:, 0]


def ref_losses(agent, flat, target_flat, batch, temperature):
    """Per-member loop: L_V, L_Q, L_π ``[M]`` each, with the stop-gradients of spec §0/§1."""
    cfg = agent.config
    layers = len(cfg.value_hidden) + 1
    online_views, target_views = agent.layout.unpack(flat), agent.target_layout.unpack(target_flat)
    out = {"value": [], "critic": [], "actor": []}
    for m in range(flat.shape[0]):
        on = {k: t[m] for k, t in online_views.items()}
        tg = {k: t[m] for k, t in target_views.items()}
        s, s2, a = batch["observations"][m], batch["next_observations"][m], batch["actions"][m]
        gv, gp = batch["value_goals"][m], batch["actor_goals"][m]
        r, mask = batch["rewards"][m], batch["masks"][m]

        qt = torch.minimum(*ref_q_heads(tg, s, gv, a, layers)).detach()
        u = qt - ref_value(on, s, gv, layers)
        weight = torch.where(u.detach() < 0, 1 - cfg.expectile, cfg.expectile)
        out["value"].append((weight * u**2).mean())

        y = (r + cfg.discount * mask * ref_value(on, s2, gv, layers)).detach()
        q1, q2 = ref_q_heads(on, s, gv, a, layers)
        out["critic"].append(((q1 - y) ** 2 + (q2 - y) ** 2).mean())

        adv = (torch.minimum(*ref_q_heads(on, s, gp, a, layers)) - ref_value(on, s, gp, layers)).detach()
        out["actor"].append(ref_actor_loss(on, s, gp, a, adv, temperature[m], len(cfg.actor_hidden)))
    return {k: torch.stack(v) for k, v in out.items()}


def random_batch(members, batch_size, seed, dtype=torch.float64):
    """Sparse rewards ``success − 1`` and masks ``1 − success`` (the success draw comes first in the seeded stream)."""
    g = torch.Generator().manual_seed(seed)
    success = (torch.rand(members, batch_size, generator=g) < 0.3).to(dtype)
    batch = shared_random_batch(members, batch_size, OBS, ACT, g, dtype)
    return dict(batch, rewards=success - 1.0, masks=1.0 - success)


def setup(members=3, seed=0, dtype=torch.float64):
    agent = GCIQL(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    g = torch.Generator().manual_seed(100 + seed)
    target = flat[:, agent.layout.group_slice("critic")].clone()
    target += 0.05 * torch.randn(target.shape, generator=g, dtype=dtype)  # a lagged target ≠ online
    batch = random_batch(members, BATCH, seed, dtype)
    temperature = torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)
    return agent, flat, target, batch, temperature


# ---------------------------------------------------------------- tests


def test_registered_and_defaults():
    assert AGENTS["gciql"] is GCIQL
    cfg = GCIQL.default_config()
    assert cfg.awr_temperature == 3.0
    s = cfg.sampling
    assert (s.value_p_curgoal, s.value_p_trajgoal, s.value_p_randomgoal, s.value_geom_sample) == (0.2, 0.5, 0.3, True)
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0, 1, 0, False)
    assert s.gc_negative


def test_parameter_counts_match_ogbench():
    agent = make_agent("gciql", None, 29, 8)
    sizes = agent.layout.group_sizes()
    assert sizes == {"critic": 1_126_402, "value": 559_105, "actor": 559_624}
    assert agent.target_layout.total == sizes["critic"]
    assert agent.layout.total + agent.target_layout.total == 3_371_533  # spec §1, incl. the target critic


def test_losses_match_reference():
    agent, flat, target, batch, temperature = setup()
    loss, info, grad = agent_grad(agent, flat, batch, temperature, target)
    ref_params = flat.detach().clone().requires_grad_(True)
    ref = ref_losses(agent, ref_params, target, batch, temperature)
    torch.testing.assert_close(info["value/loss"], ref["value"].detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(info["critic/loss"], ref["critic"].detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(info["actor/loss"], ref["actor"].detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(loss, (ref["value"] + ref["critic"] + ref["actor"]).detach())
    # Gradients (incl. every stop-gradient) equal the reference's on every parameter.
    sum(ref.values()).sum().backward()
    torch.testing.assert_close(grad, ref_params.grad, rtol=1e-9, atol=1e-12)


def test_expectile_value_critic_and_advantage_on_constant_networks():
    """Zero last-layer weights make every net a constant (its bias): hand-computable losses."""
    agent, flat, target, batch, temperature = setup(members=2)
    last = len(CONFIG.value_hidden)
    with torch.no_grad():
        views = agent.layout.unpack(flat)
        tviews = agent.target_layout.unpack(target)
        for v in (views, tviews):
            v[f"critic/q/{last}/w"].zero_()
            v[f"critic/q/{last}/b"][:, 0] = 2.0  # Q₁ = Q̄₁ = 2
            v[f"critic/q/{last}/b"][:, 1] = 3.0  # Q₂ = Q̄₂ = 3
        views[f"value/v/{last}/w"].zero_()
        views[f"value/v/{last}/b"].copy_(torch.tensor([[1.0], [3.0]]))  # V = 1 (u = +1), V = 3 (u = −1)
    loss, info, _ = agent_grad(agent, flat, batch, temperature, target)
    torch.testing.assert_close(info["value/loss"], torch.tensor([0.9 * 1.0, 0.1 * 1.0], dtype=flat.dtype))
    v = torch.tensor([1.0, 3.0], dtype=flat.dtype).unsqueeze(1)
    y = batch["rewards"] + 0.99 * batch["masks"] * v
    expected = ((2.0 - y) ** 2 + (3.0 - y) ** 2).mean(1)
    torch.testing.assert_close(info["critic/loss"], expected)
    adv = agent.advantage(
        agent.layout.unpack(flat),
        batch["observations"],
        batch["actions"],
        batch["next_observations"],
        batch["actor_goals"],
    )
    torch.testing.assert_close(adv, (2.0 - v).expand(2, BATCH))
    torch.testing.assert_close(info["actor/adv"], torch.tensor([1.0, -1.0], dtype=flat.dtype))
    score = agent.goal_score(agent.layout.unpack(flat), batch["observations"], batch["actor_goals"])
    torch.testing.assert_close(score, v.expand(2, BATCH))


def test_gradient_isolation():
    agent, flat, target, batch, temperature = setup()
    critic, value, actor = (agent.layout.group_slice(g) for g in ("critic", "value", "actor"))
    _, _, base = agent_grad(agent, flat, batch, temperature, target)

    # The actor term reaches only the actor: changing α changes L_π alone.
    _, _, other = agent_grad(agent, flat, batch, temperature + 5.0, target)
    assert torch.equal(other[:, critic], base[:, critic]) and torch.equal(other[:, value], base[:, value])
    assert not torch.allclose(other[:, actor], base[:, actor])

    # L_Q does not reach V (V(s') is frozen): changing r changes L_Q alone.
    shifted = dict(batch, rewards=batch["rewards"] + 0.5)
    _, _, other = agent_grad(agent, flat, shifted, temperature, target)
    assert torch.equal(other[:, value], base[:, value]) and torch.equal(other[:, actor], base[:, actor])
    assert not torch.allclose(other[:, critic], base[:, critic])

    # L_V does not reach the online critic (it reads the target): changing Q̄ changes L_V alone.
    _, _, other = agent_grad(agent, flat, batch, temperature, target * 1.1)
    assert torch.equal(other[:, critic], base[:, critic]) and torch.equal(other[:, actor], base[:, actor])
    assert not torch.allclose(other[:, value], base[:, value])


def test_member_independence():
    agent, flat, target, batch, temperature = setup(dtype=torch.float32)
    assert_member_independence(agent, flat, batch, temperature, target, atol=1e-6)


def test_training_smoke(walk_dataset_factory):
    agent = GCIQL(CONFIG.replace(batch_size=32), OBS, ACT)
    trainer, _ = train_smoke(agent, walk_dataset_factory(OBS, ACT), steps=30, falls=("critic/loss",))
    # The target critic moved towards the online one (EMA) but is not equal to it.
    online = trainer.state.params[:, agent.layout.group_slice("critic")]
    assert not torch.equal(trainer.state.target, online)
    assert math.isfinite(float(trainer.state.target.abs().max()))
