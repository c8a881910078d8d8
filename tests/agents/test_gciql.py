"""GCIQL (spec §1, §9): loss formulas against a plain re-implementation, gradient isolation, member independence,
parameter counts, and a short training run."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from gcrl_hpo.agents import AGENTS, make_agent
from gcrl_hpo.agents.gciql import GCIQL
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.train import Member, MemberTrainer

OBS, ACT, BATCH = 5, 3, 12
CONFIG = GCIQL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=16)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: one intra-op thread (two stall on thread hand-offs when the machine is busy)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# ---------------------------------------------------------------- independent reference


def ref_mlp(views, prefix, x, num_layers, layer_norm=True, activate_final=False, head=None):
    """Plain MLP of one member: Linear → GELU(tanh) → LayerNorm(eps 1e-6) on hidden layers."""
    for layer in range(num_layers):
        pick = (lambda t: t[head]) if head is not None else (lambda t: t)
        x = x @ pick(views[f"{prefix}/{layer}/w"]) + pick(views[f"{prefix}/{layer}/b"])
        if layer < num_layers - 1 or activate_final:
            x = F.gelu(x, approximate="tanh")
            if layer_norm:
                scale, shift = pick(views[f"{prefix}/{layer}/ln_scale"]), pick(views[f"{prefix}/{layer}/ln_bias"])
                x = F.layer_norm(x, (x.shape[-1],), weight=scale, bias=shift, eps=1e-6)
    return x


def ref_actor_loss(views, obs, goals, actions, adv, alpha, num_hidden, w_max=100.0):
    features = ref_mlp(
        views, "actor/pi", torch.cat([obs, goals], -1), num_hidden, layer_norm=False, activate_final=True
    )
    mean = features @ views["actor/pi/mean/w"] + views["actor/pi/mean/b"]
    log_prob = torch.distributions.Normal(mean, torch.ones_like(mean)).log_prob(actions).sum(-1)
    weight = torch.clamp(torch.exp(alpha * adv.detach()), max=w_max)
    return -(weight * log_prob).mean()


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
    g = torch.Generator().manual_seed(seed)

    def obs():
        return torch.randn(members, batch_size, OBS, generator=g, dtype=dtype)

    success = (torch.rand(members, batch_size, generator=g) < 0.3).to(dtype)
    return {
        "observations": obs(),
        "actions": torch.rand(members, batch_size, ACT, generator=g, dtype=dtype) * 2 - 1,
        "next_observations": obs(),
        "value_goals": obs(),
        "actor_goals": obs(),
        "rewards": success - 1.0,
        "masks": 1.0 - success,
    }


def setup(members=3, seed=0, dtype=torch.float64):
    agent = GCIQL(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    g = torch.Generator().manual_seed(100 + seed)
    target = flat[:, agent.layout.group_slice("critic")].clone()
    target += 0.05 * torch.randn(target.shape, generator=g, dtype=dtype)  # a lagged target ≠ online
    batch = random_batch(members, BATCH, seed, dtype)
    temperature = torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)
    return agent, flat, target, batch, temperature


def agent_grad(agent, flat, target, batch, temperature):
    params = flat.detach().clone().requires_grad_(True)
    loss, info = agent.losses(agent.layout.unpack(params), agent.target_layout.unpack(target), batch, temperature)
    loss.sum().backward()
    return loss.detach(), info, params.grad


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
    loss, info, grad = agent_grad(agent, flat, target, batch, temperature)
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
    loss, info, _ = agent_grad(agent, flat, target, batch, temperature)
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
    _, _, base = agent_grad(agent, flat, target, batch, temperature)

    # The actor term reaches only the actor: changing α changes L_π alone.
    _, _, other = agent_grad(agent, flat, target, batch, temperature + 5.0)
    assert torch.equal(other[:, critic], base[:, critic]) and torch.equal(other[:, value], base[:, value])
    assert not torch.allclose(other[:, actor], base[:, actor])

    # L_Q does not reach V (V(s') is frozen): changing r changes L_Q alone.
    shifted = dict(batch, rewards=batch["rewards"] + 0.5)
    _, _, other = agent_grad(agent, flat, target, shifted, temperature)
    assert torch.equal(other[:, value], base[:, value]) and torch.equal(other[:, actor], base[:, actor])
    assert not torch.allclose(other[:, critic], base[:, critic])

    # L_V does not reach the online critic (it reads the target): changing Q̄ changes L_V alone.
    _, _, other = agent_grad(agent, flat, target * 1.1, batch, temperature)
    assert torch.equal(other[:, critic], base[:, critic]) and torch.equal(other[:, actor], base[:, actor])
    assert not torch.allclose(other[:, value], base[:, value])


def test_member_independence():
    agent, flat, target, batch, temperature = setup(dtype=torch.float32)
    loss, info, grad = agent_grad(agent, flat, target, batch, temperature)
    for m in range(3):
        one = {k: v[m : m + 1] for k, v in batch.items()}
        loss_m, info_m, grad_m = agent_grad(agent, flat[m : m + 1], target[m : m + 1], one, temperature[m : m + 1])
        torch.testing.assert_close(loss_m, loss[m : m + 1], rtol=1e-5, atol=1e-6)
        for key in info:
            torch.testing.assert_close(info_m[key], info[key][m : m + 1], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(grad_m, grad[m : m + 1], rtol=1e-4, atol=1e-6)


def synthetic_dataset(episodes=8, length=40, seed=0):
    """Compact dataset of smooth random walks (OGBench layout: last two states terminal, last one invalid)."""
    rng = np.random.default_rng(seed)
    n = episodes * length
    steps = rng.normal(scale=0.1, size=(episodes, length, OBS)).cumsum(axis=1)
    observations = steps.reshape(n, OBS).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, ACT)).astype(np.float32)
    last = np.arange(length - 1, n, length)
    terminals = np.zeros(n, np.float32)
    terminals[last] = 1.0
    terminals[last - 1] = 1.0
    valids = np.ones(n, np.float32)
    valids[last] = 0.0
    return GoalDataset(observations, actions, terminals, valids, source="synthetic")


def test_training_smoke():
    agent = GCIQL(CONFIG.replace(batch_size=32), OBS, ACT)
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 1, 3e-3, 0.5)]
    trainer = MemberTrainer(agent, synthetic_dataset(), members)
    history = []
    trainer.train(30, log_every=1, callback=lambda step, info: history.append({k: v.clone() for k, v in info.items()}))
    stacked = {k: torch.stack([h[k] for h in history]) for k in history[0]}  # [steps, M]
    for key, values in stacked.items():
        assert torch.isfinite(values).all(), key
    assert trainer.state.active.all()
    assert (trainer.state.steps == 30).all()
    critic = stacked["critic/loss"]
    assert (critic[-5:].mean(0) < critic[:5].mean(0)).all()
    # The target critic moved towards the online one (EMA) but is not equal to it.
    online = trainer.state.params[:, agent.layout.group_slice("critic")]
    assert not torch.equal(trainer.state.target, online)
    assert math.isfinite(float(trainer.state.target.abs().max()))
