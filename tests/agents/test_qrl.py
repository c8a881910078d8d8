"""QRL (spec §3, §9): the IQE union length against brute force (values and gradients), loss formulas against a plain
re-implementation, gradient isolation, member independence, parameter counts, and a short training run."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from agent_reference import agent_grad, assert_member_independence, random_batch, ref_actor_loss, ref_mlp, train_smoke

from gcrl_hpo.agents.iqe import interval_union_length, iqe_distance
from gcrl_hpo.agents.qrl import QRL
from gcrl_hpo.agents.registry import AGENTS, make_agent

OBS, ACT, BATCH, LATENT = 5, 3, 10, 16
CONFIG = QRL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), latent_dim=LATENT, batch_size=16)


# ---------------------------------------------------------------- independent references


def union_by_merging(x, y) -> np.ndarray:
    """Explicit union: sort the non-empty intervals by start and merge overlapping ones (float64, Python loops)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    out = np.zeros(x.shape[:-1])
    for idx in np.ndindex(*x.shape[:-1]):
        total, current = 0.0, None
        for a, b in sorted((a, b) for a, b in zip(x[idx], y[idx], strict=True) if a < b):
            if current is not None and a <= current[1]:
                current[1] = max(current[1], b)
                continue
            if current is not None:
                total += current[1] - current[0]
            current = [a, b]
        out[idx] = total + (current[1] - current[0] if current is not None else 0.0)
    return out


def union_by_inclusion_exclusion(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``|∪ I_j| = Σ_{S ≠ ∅} (−1)^{|S|+1} relu(min_S y − max_S x)`` (an empty interval makes every term with it 0).

    Differentiable with autograd, so it also gives reference gradients (exact where no endpoints tie).
    """
    n = x.shape[-1]
    subsets = [s for r in range(1, n + 1) for s in itertools.combinations(range(n), r)]
    member = torch.tensor([[j in s for j in range(n)] for s in subsets])  # [S, n]
    sign = torch.tensor([1.0 if len(s) % 2 else -1.0 for s in subsets], dtype=x.dtype)
    low = torch.where(member, y.unsqueeze(-2), torch.inf).amin(-1)  # min_S y  [..., S]
    high = torch.where(member, x.unsqueeze(-2), -torch.inf).amax(-1)  # max_S x
    return (sign * F.relu(low - high)).sum(-1)


def ref_distance(views, src, dst, layers):
    """d(src, dst) of one member: φ by the plain MLP, union lengths by inclusion–exclusion."""
    alpha = torch.sigmoid(views["value/iqe/alpha_logit"][0])
    zs, zg = ref_mlp(views, "value/phi", src, layers), ref_mlp(views, "value/phi", dst, layers)
    comps = union_by_inclusion_exclusion(zs.view(-1, LATENT // 8, 8), zg.view(-1, LATENT // 8, 8))
    return alpha * comps.mean(-1) + (1 - alpha) * comps.max(-1).values


def ref_losses(agent, flat, batch, temperature):
    """Per-member loop: L_val, L_λ, L_π (and d⁻, d⁺) with the stop-gradients of spec §3."""
    cfg = agent.config
    views = agent.layout.unpack(flat)
    out = {"value": [], "dual": [], "actor": [], "d_neg": [], "d_pos": []}
    for m in range(flat.shape[0]):
        v = {k: t[m] for k, t in views.items()}
        s, s2, a = batch["observations"][m], batch["next_observations"][m], batch["actions"][m]
        gv, gp = batch["value_goals"][m], batch["actor_goals"][m]
        layers = len(cfg.value_hidden) + 1
        d_neg, d_pos = ref_distance(v, s, gv, layers), ref_distance(v, s, s2, layers)
        neg_loss = (100 * F.softplus(5 - d_neg / 100)).mean()
        pos_loss = (F.relu(d_pos - 1) ** 2).mean()
        lam = torch.exp(v["dual/lambda/log"][0])
        out["value"].append(neg_loss + lam.detach() * pos_loss)
        out["dual"].append(lam * (cfg.dual_margin - pos_loss.detach()))
        adv = (ref_distance(v, s, gp, layers) - ref_distance(v, s2, gp, layers)).detach()
        out["actor"].append(ref_actor_loss(v, s, gp, a, adv, temperature[m], len(cfg.actor_hidden)))
        out["d_neg"].append(d_neg.mean())
        out["d_pos"].append(d_pos.mean())
    return {k: torch.stack(t) for k, t in out.items()}


def setup(members=3, seed=0, dtype=torch.float64):
    agent = QRL(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    with torch.no_grad():  # non-default α_m and λ so that both enter the formulas
        views = agent.layout.unpack(flat)
        views["value/iqe/alpha_logit"].copy_(torch.linspace(-0.8, 0.6, members, dtype=dtype).unsqueeze(1))
        views["dual/lambda/log"].copy_(torch.linspace(0.4, -0.3, members, dtype=dtype).unsqueeze(1))
    # a nearby next state (d⁺ straddles the margin 1)
    batch = random_batch(members, BATCH, OBS, ACT, torch.Generator().manual_seed(seed), dtype, next_step=0.3)
    temperature = torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)
    return agent, flat, batch, temperature


# ---------------------------------------------------------------- IQE


@pytest.mark.parametrize(
    ("x", "y", "length"),
    [
        ([0.0, 1.0], [2.0, 3.0], 3.0),  # overlapping: [0, 2] ∪ [1, 3] = [0, 3]
        ([0.0, 2.0], [1.0, 3.0], 2.0),  # disjoint
        ([0.0, 1.0], [5.0, 2.0], 5.0),  # nested
        ([0.0, 1.0], [1.0, 2.0], 2.0),  # touching
        ([0.0, 0.0], [1.0, 1.0], 1.0),  # duplicates
        ([2.0, 3.0], [1.0, 0.0], 0.0),  # both backwards (x > y): empty
        ([1.0, 1.0], [1.0, 2.0], 1.0),  # a zero-length interval tied with a start
        ([1.0, 0.5], [0.0, 2.0], 1.5),  # one backwards interval is ignored
        ([0.0, 4.0, 1.0, 9.0], [2.0, 5.0, 3.0, 8.0], 4.0),  # [0, 3] ∪ [4, 5], the last is backwards
    ],
)
def test_union_length_of_hand_made_intervals(x, y, length):
    got = interval_union_length(torch.tensor(x, dtype=torch.float64), torch.tensor(y, dtype=torch.float64))
    assert got.item() == pytest.approx(length, abs=1e-12)


def test_union_length_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(6, 7, 8, generator=g, dtype=torch.float64)
    y = torch.randn(6, 7, 8, generator=g, dtype=torch.float64)
    # small integers make ties (shared endpoints, duplicates, zero-length intervals) common
    xi = torch.randint(0, 5, (300, 8), generator=g).to(torch.float64)
    yi = torch.randint(0, 5, (300, 8), generator=g).to(torch.float64)
    for a, b in ((x, y), (xi, yi)):
        expected = union_by_merging(a.numpy(), b.numpy())
        np.testing.assert_allclose(interval_union_length(a, b).numpy(), expected, atol=1e-12)
        np.testing.assert_allclose(union_by_inclusion_exclusion(a, b).numpy(), expected, atol=1e-10)
    # and a fine-grid integral of the coverage for one component
    grid = torch.linspace(-4, 4, 400_001, dtype=torch.float64)
    covered = ((grid[:, None] >= x[0, 0]) & (grid[:, None] <= y[0, 0])).any(1).double().mean() * 8.0
    assert interval_union_length(x[0, 0], y[0, 0]).item() == pytest.approx(covered.item(), abs=1e-3)


def test_union_length_gradient():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(4, 3, 8, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(4, 3, 8, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(interval_union_length, (x, y))
    weights = torch.randn(4, 3, generator=g, dtype=torch.float64)
    gx, gy = torch.autograd.grad((interval_union_length(x, y) * weights).sum(), (x, y))
    rx, ry = torch.autograd.grad((union_by_inclusion_exclusion(x, y) * weights).sum(), (x, y))
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gy, ry)
    # each coordinate's derivative is −1 (a start of a piece), +1 (an end) or 0, times the upstream weight
    assert set(torch.unique(gx / weights.unsqueeze(-1)).tolist()) <= {-1.0, 0.0}
    assert set(torch.unique(gy / weights.unsqueeze(-1)).tolist()) <= {0.0, 1.0}


def test_iqe_distance_mixes_mean_and_max():
    # K = 2 components of 8: component 0 has one interval [0, 2], component 1 has [0, 1] ∪ [3, 4]
    x = torch.full((1, 1, 16), 5.0, dtype=torch.float64)
    y = torch.zeros((1, 1, 16), dtype=torch.float64)
    x[0, 0, 0], y[0, 0, 0] = 0.0, 2.0
    x[0, 0, 8], y[0, 0, 8], x[0, 0, 9], y[0, 0, 9] = 0.0, 1.0, 3.0, 4.0
    p = torch.tensor([[0.3]], dtype=torch.float64)
    alpha = torch.sigmoid(p).item()
    expected = alpha * (2.0 + 2.0) / 2 + (1 - alpha) * 2.0
    assert iqe_distance(x, y, p).item() == pytest.approx(expected)
    x[0, 0, 9], y[0, 0, 9] = 3.0, 7.0  # component 1 now 1 + 4 = 5
    expected = alpha * (2.0 + 5.0) / 2 + (1 - alpha) * 5.0
    assert iqe_distance(x, y, p).item() == pytest.approx(expected)
    assert iqe_distance(y, y, p).item() == 0.0  # d(z, z) = 0


# ---------------------------------------------------------------- agent


def test_registered_and_defaults():
    assert AGENTS["qrl"] is QRL
    cfg = QRL.default_config()
    assert cfg.awr_temperature == 3.0 and cfg.dual_margin == 0.05 and cfg.latent_dim == 512
    s = cfg.sampling
    assert (s.value_p_curgoal, s.value_p_trajgoal, s.value_p_randomgoal) == (0.0, 0.0, 1.0)
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0, 1, 0, False)
    assert not s.gc_negative
    with pytest.raises(ValueError, match="multiple of 8"):
        QRL(CONFIG.replace(latent_dim=12), OBS, ACT)


def test_parameter_counts_match_ogbench():
    agent = make_agent("qrl", None, 29, 8)
    assert agent.target_layout is None
    assert agent.layout.group_sizes() == {"value": 806_401, "dual": 1, "actor": 559_624}
    assert agent.layout.total == 1_366_026  # spec §3, AWR variant (no dynamics model)


def test_losses_match_reference():
    agent, flat, batch, temperature = setup()
    loss, info, grad = agent_grad(agent, flat, batch, temperature)
    ref_params = flat.detach().clone().requires_grad_(True)
    ref = ref_losses(agent, ref_params, batch, temperature)
    assert (info["value/d_pos_loss"] > 0).all()  # the L_pos branch is active
    for key, ref_key in (("value/loss", "value"), ("dual/loss", "dual"), ("actor/loss", "actor")):
        torch.testing.assert_close(info[key], ref[ref_key].detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(info["value/d_neg_mean"], ref["d_neg"].detach())
    torch.testing.assert_close(info["value/d_pos_mean"], ref["d_pos"].detach())
    torch.testing.assert_close(loss, (ref["value"] + ref["dual"] + ref["actor"]).detach())
    (ref["value"] + ref["dual"] + ref["actor"]).sum().backward()
    torch.testing.assert_close(grad, ref_params.grad, rtol=1e-8, atol=1e-10)


def test_gradient_isolation():
    agent, flat, batch, temperature = setup()
    value, dual, actor = (agent.layout.group_slice(g) for g in ("value", "dual", "actor"))
    loss, info, base = agent_grad(agent, flat, batch, temperature)
    # ℓ gets only L_λ's gradient λ·(ε − L_pos); L_val uses sg(λ).
    lam, pos = info["dual/lambda"], info["value/d_pos_loss"]
    torch.testing.assert_close(base[:, dual][:, 0], lam * (CONFIG.dual_margin - pos))
    # The actor term reaches only the actor.
    _, _, other = agent_grad(agent, flat, batch, temperature + 5.0)
    assert torch.equal(other[:, value], base[:, value]) and torch.equal(other[:, dual], base[:, dual])
    assert not torch.allclose(other[:, actor], base[:, actor])
    # Doubling λ doubles L_pos's gradient on φ but leaves L_neg's: the value grad is linear in sg(λ) there.
    with torch.no_grad():
        flat2 = flat.clone()
        agent.layout.unpack(flat2)["dual/lambda/log"].add_(np.log(2.0))
    _, _, g2 = agent_grad(agent, flat2, batch, temperature)
    _, _, g0 = agent_grad(agent, flat2.index_fill(1, torch.tensor([dual.start]), -1e3), batch, temperature)  # λ = 0
    assert not torch.allclose(base[:, value], g0[:, value])  # sg(λ)·L_pos does reach φ
    torch.testing.assert_close(g2[:, value] - g0[:, value], 2 * (base[:, value] - g0[:, value]), rtol=1e-7, atol=1e-10)


def test_advantage_and_goal_score():
    agent, flat, batch, _ = setup(members=2)
    views = agent.layout.unpack(flat)
    s, s2, g = batch["observations"], batch["next_observations"], batch["actor_goals"]
    d_sg, d_s2g = agent.distance(views, s, g), agent.distance(views, s2, g)
    torch.testing.assert_close(agent.advantage(views, s, batch["actions"], s2, g), d_sg - d_s2g)
    torch.testing.assert_close(agent.goal_score(views, s, g), -d_sg)
    assert (agent.distance(views, s, s).abs() < 1e-12).all()  # d(s, s) = 0


def test_member_independence():
    agent, flat, batch, temperature = setup(dtype=torch.float32)
    assert_member_independence(agent, flat, batch, temperature, atol=1e-5)


def test_training_smoke(walk_dataset_factory):
    agent = QRL(CONFIG.replace(batch_size=32), OBS, ACT)
    # L_neg falls as random goals are pushed apart
    train_smoke(agent, walk_dataset_factory(OBS, ACT), steps=30, falls=("value/d_neg_loss",))
