"""CRL (spec §4, §9): the contrastive BCE on hand-set logits, loss formulas against a plain re-implementation,
gradient isolation, member independence, parameter counts, and a short training run."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from agent_reference import agent_grad, assert_member_independence, random_batch, ref_actor_loss, ref_mlp, train_smoke

from gcrl_hpo.agents.crl import CRL, contrastive_loss
from gcrl_hpo.agents.registry import AGENTS, make_agent

OBS, ACT, BATCH, LATENT = 5, 3, 9, 16
CONFIG = CRL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), latent_dim=LATENT, batch_size=16)
#: log 1e-6 ≈ −13.8: the floor older OGBench versions put on both logits (before "Improve the stability of CRL").
OLD_FLOOR = math.log(1e-6)


# ---------------------------------------------------------------- independent reference


def ref_bce(logits):
    """Mean sigmoid BCE of a B × B logit matrix against the identity (PyTorch's own BCE-with-logits)."""
    return F.binary_cross_entropy_with_logits(logits, torch.eye(logits.shape[-1], dtype=logits.dtype))


def ref_losses(agent, flat, batch, temperature):
    """Per-member, per-head loops: L_Q, L_V, L_π (spec §4, §9)."""
    cfg = agent.config
    layers = len(cfg.value_hidden) + 1
    views = agent.layout.unpack(flat)
    out = {"critic": [], "value": [], "actor": []}
    for m in range(flat.shape[0]):
        v = {k: t[m] for k, t in views.items()}
        s, a = batch["observations"][m], batch["actions"][m]
        gv, gp = batch["value_goals"][m], batch["actor_goals"][m]
        per_head, q_actor = [], []
        for e in range(2):
            phi = ref_mlp(v, "critic/phi", torch.cat([s, a], -1), layers, head=e)
            per_head.append(ref_bce(phi @ ref_mlp(v, "critic/psi", gv, layers, head=e).T / math.sqrt(LATENT)))
            q_actor.append((phi * ref_mlp(v, "critic/psi", gp, layers, head=e)).sum(-1) / math.sqrt(LATENT))
        out["critic"].append(torch.stack(per_head).mean())
        phi_v = ref_mlp(v, "value/phi", s, layers)
        out["value"].append(ref_bce(phi_v @ ref_mlp(v, "value/psi", gv, layers).T / math.sqrt(LATENT)))
        v_actor = (phi_v * ref_mlp(v, "value/psi", gp, layers)).sum(-1) / math.sqrt(LATENT)
        # current OGBench and spec §4: min-Q minus V on the raw logits
        adv = (torch.minimum(*q_actor) - v_actor).detach()
        out["actor"].append(ref_actor_loss(v, s, gp, a, adv, temperature[m], len(cfg.actor_hidden)))
    return {k: torch.stack(t) for k, t in out.items()}


def setup(members=3, seed=0, dtype=torch.float64):
    agent = CRL(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    batch = random_batch(members, BATCH, OBS, ACT, torch.Generator().manual_seed(seed), dtype)
    temperature = torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)
    return agent, flat, batch, temperature


# ---------------------------------------------------------------- tests


def test_contrastive_bce_of_hand_set_logits():
    # φ = 2·e_i, ψ_j = c_j·e_j with d = 4: logits φ·ψ/√d = diag(c) (zero off the diagonal)
    c = torch.tensor([1.5, -2.0, 0.0], dtype=torch.float64)
    phi = 2.0 * torch.eye(3, 4, dtype=torch.float64).unsqueeze(0)
    psi = (c.unsqueeze(1) * torch.eye(3, 4, dtype=torch.float64)).unsqueeze(0)
    loss, logits = contrastive_loss(phi, psi)
    torch.testing.assert_close(logits[0], torch.diag(c))
    # diagonal: −log σ(c); off-diagonal (6 entries of logit 0): −log(1 − σ(0)) = log 2
    expected = (F.softplus(-c).sum() + 6 * math.log(2.0)) / 9
    torch.testing.assert_close(loss, expected.view(1))
    # large logits stay finite and match the stable reference
    logits = torch.tensor([[80.0, -90.0], [95.0, -70.0]], dtype=torch.float64)
    phi = torch.cat([logits, torch.zeros(2, 2, dtype=torch.float64)], 1).unsqueeze(0)  # d = 4: φψᵀ/2 = logits
    psi = 2.0 * torch.eye(2, 4, dtype=torch.float64).unsqueeze(0)
    loss, _ = contrastive_loss(phi, psi)
    torch.testing.assert_close(loss, ref_bce(logits).view(1))
    assert loss.item() == pytest.approx((0 + 0 + 95 + 70) / 4, rel=1e-9)


def test_registered_and_defaults():
    assert AGENTS["crl"] is CRL
    cfg = CRL.default_config()
    assert cfg.awr_temperature == 3.0 and cfg.latent_dim == 512
    s = cfg.sampling
    assert (s.value_p_curgoal, s.value_p_trajgoal, s.value_p_randomgoal, s.value_geom_sample) == (0, 1, 0, True)
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0, 1, 0, False)
    assert not s.gc_negative


def test_parameter_counts_match_ogbench():
    agent = make_agent("crl", None, 29, 8)
    assert agent.target_layout is None
    assert agent.layout.group_sizes() == {"critic": 3_233_792, "value": 1_612_800, "actor": 559_624}
    assert agent.layout.total == 5_406_216  # spec §4, with the AWR V net
    assert agent.layout.total - agent.layout.group_sizes()["value"] == 3_793_416  # the DDPG+BC count


def test_losses_match_reference():
    agent, flat, batch, temperature = setup()
    loss, info, grad = agent_grad(agent, flat, batch, temperature)
    ref_params = flat.detach().clone().requires_grad_(True)
    ref = ref_losses(agent, ref_params, batch, temperature)
    for key, ref_key in (("critic/loss", "critic"), ("value/loss", "value"), ("actor/loss", "actor")):
        torch.testing.assert_close(info[key], ref[ref_key].detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(loss, (ref["critic"] + ref["value"] + ref["actor"]).detach())
    (ref["critic"] + ref["value"] + ref["actor"]).sum().backward()
    torch.testing.assert_close(grad, ref_params.grad, rtol=1e-9, atol=1e-12)


def test_advantage_is_min_q_minus_v_on_raw_logits_and_goal_score():
    agent, flat, batch, _ = setup(members=2)
    views = agent.layout.unpack(flat)
    s, a, g = batch["observations"], batch["actions"], batch["actor_goals"]
    v = agent.goal_score(views, s, g)
    expected_v = (agent.value_phi(views, s) * agent.value_psi(views, g)).sum(-1) / math.sqrt(LATENT)
    torch.testing.assert_close(v, expected_v)
    q = (agent.critic_phi(views, s, a) * agent.critic_psi(views, g)).sum(-1).min(1).values / math.sqrt(LATENT)
    torch.testing.assert_close(agent.advantage(views, s, a, batch["next_observations"], g), q - v)
    # Scaling ψ_V's last layer by 300 pushes V logits far below log 1e-6 ≈ −13.8, where the old OGBench floor bound:
    # the advantage must stay min Q − V of the raw logits there.
    last = len(CONFIG.value_hidden)
    with torch.no_grad():
        views[f"value/psi/{last}/w"].mul_(300.0)
        views[f"value/psi/{last}/b"].fill_(0.0)
    v = agent.goal_score(views, s, g)
    low = v < OLD_FLOOR
    assert low.any() and (v > -OLD_FLOOR).any()
    adv = agent.advantage(views, s, a, batch["next_observations"], g)
    torch.testing.assert_close(adv, q - v)
    floored = q.clamp(min=OLD_FLOOR) - v.clamp(min=OLD_FLOOR)
    # where V < −13.8 the floored advantage is off by −13.8 − V (> 0): the raw one is larger by exactly that
    torch.testing.assert_close(adv[low] - floored[low], (OLD_FLOOR - v[low]) - (OLD_FLOOR - q[low]).clamp(min=0))
    assert (adv[low] - floored[low]).abs().max() > 1.0


def test_advantage_of_a_hand_set_sample_below_the_old_floor():
    # ψ_e(g) = ψ_V(g) = e₀ and d = 16 (√d = 4): φ₁ = −80 e₀, φ₂ = −100 e₀ give Q logits −20 and −25, φ_V = −160 e₀
    # a V logit of −40, all below log 1e-6 ≈ −13.8. A = min(−20, −25) − (−40) = 15; the old floor gave 0.
    agent = CRL(CONFIG, OBS, ACT)
    unit = torch.zeros(LATENT, dtype=torch.float64)
    unit[0] = 1.0
    agent.critic_psi = lambda params, goals: unit.expand(1, 2, 1, LATENT)
    agent.value_psi = lambda params, goals: unit.expand(1, 1, LATENT)
    critic_phi = torch.stack([-80.0 * unit, -100.0 * unit]).view(1, 2, 1, LATENT)
    value_phi = (-160.0 * unit).view(1, 1, LATENT)
    adv = agent._advantage(critic_phi, value_phi, {}, torch.zeros(1, 1, OBS, dtype=torch.float64))
    assert adv.shape == (1, 1) and float(adv) == pytest.approx(15.0, abs=1e-12)


def test_gradient_isolation():
    agent, flat, batch, temperature = setup()
    critic, value, actor = (agent.layout.group_slice(g) for g in ("critic", "value", "actor"))
    _, _, base = agent_grad(agent, flat, batch, temperature)
    # The actor term reaches only the actor.
    _, _, other = agent_grad(agent, flat, batch, temperature + 5.0)
    assert torch.equal(other[:, critic], base[:, critic]) and torch.equal(other[:, value], base[:, value])
    assert not torch.allclose(other[:, actor], base[:, actor])
    # Each contrastive term reaches only its own net: perturbing V's parameters leaves the critic's gradient.
    with torch.no_grad():
        shifted = flat.clone()
        shifted[:, value] *= 1.2
    _, _, other = agent_grad(agent, shifted, batch, temperature)
    assert torch.equal(other[:, critic], base[:, critic])
    assert not torch.allclose(other[:, value], base[:, value])
    with torch.no_grad():
        shifted = flat.clone()
        shifted[:, critic] *= 1.2
    _, _, other = agent_grad(agent, shifted, batch, temperature)
    assert torch.equal(other[:, value], base[:, value])


def test_member_independence():
    agent, flat, batch, temperature = setup(dtype=torch.float32)
    assert_member_independence(agent, flat, batch, temperature, atol=1e-6)


def test_training_smoke(walk_dataset_factory):
    agent = CRL(CONFIG.replace(batch_size=32), OBS, ACT)
    _, stacked = train_smoke(agent, walk_dataset_factory(OBS, ACT), steps=30, falls=("critic/loss", "value/loss"))
    # positives are told apart from the in-batch negatives
    assert (stacked["critic/logits_pos"][-1] > stacked["critic/logits_neg"][-1]).all()
