"""HIQL: loss formulas against a plain per-member transcription of OGBench's (float64), the stop-gradients, member
independence, parameter counts against OGBench's Flax modules, acting, and a short training run."""

from __future__ import annotations

import math

import torch
from agent_reference import agent_grad, assert_member_independence, ref_mlp, train_smoke
from agent_reference import random_batch as shared_random_batch

from gcrl_hpo.agents.hiql import HIQL
from gcrl_hpo.agents.registry import AGENTS, make_agent
from gcrl_hpo.training.train import Member, MemberTrainer

OBS, ACT, BATCH, REP = 5, 3, 12, 4
CONFIG = HIQL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=16, rep_dim=REP)


# ---------------------------------------------------------------- independent transcription (one member)


def ref_phi(v, s, g):
    z = ref_mlp(v, "goal_rep/phi", torch.cat([s, g], -1), 3)
    return z / torch.sqrt((z**2).sum(-1, keepdim=True)) * math.sqrt(z.shape[-1])


def ref_v_heads(v, s, g, phi_params=None):
    rep = ref_phi(phi_params if phi_params is not None else v, s, g)
    return [ref_mlp(v, "value/v", torch.cat([s, rep], -1), 3, head=e)[:, 0] for e in range(2)]


def ref_gaussian_mean(v, prefix, x):
    return (
        ref_mlp(v, prefix, x, 2, layer_norm=False, activate_final=True) @ v[f"{prefix}/mean/w"] + v[f"{prefix}/mean/b"]
    )


def log_normal(mean, x):
    return torch.distributions.Normal(mean, torch.ones_like(mean)).log_prob(x).sum(-1)


def ref_losses(on, tg, batch, m, alpha, cfg):
    """OGBench's ``HIQLAgent.total_loss`` for member ``m``: (value, low actor, high actor) losses."""
    s, s2, a = batch["observations"][m], batch["next_observations"][m], batch["actions"][m]
    gv, w, gh, t = (batch[k][m] for k in ("value_goals", "low_actor_goals", "actor_goals", "high_actor_targets"))
    r, mask = batch["rewards"][m], batch["masks"][m]
    frozen = {k: x.detach() for k, x in on.items()}  # network.params: no gradient
    target = {**frozen, **tg}  # the target's V MLPs, the online φ (shared, no gradient)
    nv1, nv2 = ref_v_heads(target, s2, gv)
    v1t, v2t = ref_v_heads(target, s, gv)
    q = r + cfg.discount * mask * torch.minimum(nv1, nv2)
    adv = q - (v1t + v2t) / 2
    v1, v2 = ref_v_heads(on, s, gv)
    weight = torch.where(adv >= 0, cfg.expectile, 1 - cfg.expectile)
    q1, q2 = r + cfg.discount * mask * nv1, r + cfg.discount * mask * nv2
    value = (weight * (q1 - v1) ** 2).mean() + (weight * (q2 - v2) ** 2).mean()

    def v_mean(x, g):
        return sum(ref_v_heads(frozen, x, g)) / 2

    low_w = torch.clamp(torch.exp((v_mean(s2, w) - v_mean(s, w)) * alpha), max=100.0)
    low_reps = ref_phi(on, s, w).detach()  # low_actor_rep_grad = False
    low = -(low_w * log_normal(ref_gaussian_mean(on, "actor/low", torch.cat([s, low_reps], -1)), a)).mean()
    high_w = torch.clamp(torch.exp((v_mean(t, gh) - v_mean(s, gh)) * alpha), max=100.0)
    high_target = ref_phi(frozen, s, t)
    high = -(high_w * log_normal(ref_gaussian_mean(on, "actor/high", torch.cat([s, gh], -1)), high_target)).mean()
    return value, low, high


def setup(members=3, dtype=torch.float64):
    agent = HIQL(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    g = torch.Generator().manual_seed(7)
    target = flat[:, agent.layout.group_slice("value")].clone()
    target += 0.05 * torch.randn(target.shape, generator=g, dtype=dtype)  # a lagged target ≠ online
    success = (torch.rand(members, BATCH, generator=g) < 0.3).to(dtype)
    batch = shared_random_batch(members, BATCH, OBS, ACT, g, dtype)
    batch.update(rewards=success - 1.0, masks=1.0 - success)
    for key in ("low_actor_goals", "high_actor_targets"):
        batch[key] = torch.randn(members, BATCH, OBS, generator=g, dtype=dtype)
    temperature = torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)
    return agent, flat, target, batch, temperature


# ---------------------------------------------------------------- tests


def test_registered_defaults_and_ogbench_parameter_counts():
    assert AGENTS["hiql"] is HIQL and HIQL.hierarchical and HIQL.has_value
    cfg = HIQL.default_config()
    assert (cfg.awr_temperature, cfg.expectile, cfg.rep_dim, cfg.subgoal_steps, cfg.tau) == (3.0, 0.7, 10, 25, 0.005)
    s = cfg.sampling
    assert (s.value_p_curgoal, s.value_p_trajgoal, s.value_p_randomgoal, s.value_geom_sample) == (0.2, 0.5, 0.3, True)
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0, 1, 0, False)
    # OGBench's HIQLAgent.create at 512×3, obs 29, act 8 (counted from its Flax params): goal_rep 563,722,
    # value 1,098,754 (target the same), low actor 549,896, high actor 560,650
    agent = make_agent("hiql", None, 29, 8)
    assert agent.layout.group_sizes() == {"goal_rep": 563_722, "value": 1_098_754, "actor": 549_896 + 560_650}
    assert agent.target_layout.total == 1_098_754


def test_losses_and_gradients_match_the_transcription():
    agent, flat, target, batch, temperature = setup()
    loss, info, grad = agent_grad(agent, flat, batch, temperature, target)
    params = flat.detach().clone().requires_grad_(True)
    views, target_views = agent.layout.unpack(params), agent.target_layout.unpack(target)
    refs = [
        ref_losses(
            {k: t[m] for k, t in views.items()},
            {k: t[m] for k, t in target_views.items()},
            batch,
            m,
            temperature[m],
            CONFIG,
        )  # fmt: skip
        for m in range(flat.shape[0])
    ]
    value, low, high = (torch.stack(parts) for parts in zip(*refs, strict=True))
    for key, ref in (("value/loss", value), ("low_actor/loss", low), ("high_actor/loss", high)):
        torch.testing.assert_close(info[key], ref.detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(loss, (value + low + high).detach(), rtol=1e-10, atol=1e-12)
    (value + low + high).sum().backward()
    torch.testing.assert_close(grad, params.grad, rtol=1e-9, atol=1e-12)
    assert info["actor/advantages"].shape == (3, BATCH)


def test_phi_learns_only_from_the_value_loss():
    agent, flat, target, batch, temperature = setup()
    params = flat.detach().clone().requires_grad_(True)
    loss, _ = agent.losses(agent.layout.unpack(params), agent.target_layout.unpack(target), batch, temperature)
    phi = agent.layout.group_slice("goal_rep")
    value_only = flat.detach().clone().requires_grad_(True)
    v_loss, _ = agent._value_loss(agent.layout.unpack(value_only), agent.target_layout.unpack(target), batch, None)
    v_loss.sum().backward()
    loss.sum().backward()
    torch.testing.assert_close(params.grad[:, phi], value_only.grad[:, phi], rtol=1e-10, atol=1e-13)
    assert params.grad[:, phi].abs().sum() > 0


def test_acting_goes_through_the_renormalised_high_level_mean():
    agent, flat, _, batch, _ = setup(members=2)
    views = agent.layout.unpack(flat)
    s, g = batch["observations"], batch["actor_goals"]
    action = agent.actor_mean(views, s, g)
    for m in range(2):
        v = {k: t[m] for k, t in views.items()}
        z = ref_gaussian_mean(v, "actor/high", torch.cat([s[m], g[m]], -1))
        z = z / z.norm(dim=-1, keepdim=True) * math.sqrt(REP)
        torch.testing.assert_close(action[m], ref_gaussian_mean(v, "actor/low", torch.cat([s[m], z], -1)))


def test_member_independence():
    agent, flat, target, batch, temperature = setup(members=3)
    assert_member_independence(agent, flat, batch, temperature, target)


def test_training_smoke_with_hierarchical_goals(walk_dataset_factory):
    agent = make_agent("hiql", CONFIG.replace(batch_size=32, subgoal_steps=5), OBS, ACT)
    trainer, _ = train_smoke(agent, walk_dataset_factory(OBS, ACT), steps=30, falls=("value/loss",))
    assert trainer.sampler.subgoal_steps == 5
    assert not torch.equal(trainer.state.target, trainer.state.params[:, agent.layout.group_slice("value")])
    bf16 = MemberTrainer(agent, walk_dataset_factory(OBS, ACT), [Member(0, 0, 1e-3, 3.0)], precision="bfloat16")
    bf16.train(3)
    assert torch.isfinite(bf16.state.params).all()


def test_each_level_takes_its_own_temperature_where_a_member_or_the_config_sets_one():
    agent, flat, target, batch, temperature = setup()
    views, target_views = agent.layout.unpack(flat), agent.target_layout.unpack(target)
    # member 0 sets α_l = 5 (its α is 0), member 2 sets α_h = 1 (its α is 10); NaN: the member's α
    hyper = {
        "low_alpha": torch.tensor([5.0, math.nan, math.nan]),
        "high_alpha": torch.tensor([math.nan, math.nan, 1.0]),
    }
    _, info = agent.losses(views, target_views, batch, temperature, hyper=hyper)
    expected = {"low": [5.0, 3.0, 10.0], "high": [0.0, 3.0, 1.0]}
    for level in ("low", "high"):
        for m, alpha in enumerate(expected[level]):
            _, ref = agent.losses(views, target_views, batch, torch.full((3,), alpha, dtype=flat.dtype))
            torch.testing.assert_close(info[f"{level}_actor/loss"][m], ref[f"{level}_actor/loss"][m])
    # the config's value, for every member that carries none
    config_level = HIQL(CONFIG.replace(high_alpha=2.0), OBS, ACT)
    _, info = config_level.losses(views, target_views, batch, temperature)
    _, ref = agent.losses(views, target_views, batch, torch.full((3,), 2.0, dtype=flat.dtype))
    torch.testing.assert_close(info["high_actor/loss"], ref["high_actor/loss"])
    _, same_alpha = agent.losses(views, target_views, batch, temperature)
    torch.testing.assert_close(info["low_actor/loss"], same_alpha["low_actor/loss"])
