"""DDPG+BC policy extraction (spec §0, §1, §3, §4) for GCIQL, QRL and CRL: losses and gradients against float64
transcriptions of the formulas, the layouts (parameter counts), the configuration errors, and training with batched
members in float32 and bfloat16, each member with its own α."""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from agent_reference import (
    agent_grad,
    assert_member_independence,
    random_batch,
    ref_actor_mean,
    ref_ddpgbc_actor_loss,
    ref_iqe,
    ref_mlp,
    stop_gradient,
)

from gcrl_hpo.agents.awr import ADVANTAGES_KEY
from gcrl_hpo.agents.config import AgentConfig
from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.registry import agent_class, make_agent
from gcrl_hpo.training.train import Member, MemberTrainer

OBS, ACT, BATCH, LATENT = 5, 3, 10, 16
DDPGBC_AGENTS = ("gciql", "qrl", "crl")


def small_config(name: str, width: int = 16, batch: int = 16) -> AgentConfig:
    return (
        agent_class(name)
        .default_config()
        .replace(
            actor_hidden=(width, width),
            value_hidden=(width, width),
            latent_dim=LATENT,
            batch_size=batch,
            extractor="ddpgbc",
        )
    )


# ---------------------------------------------------------------- float64 transcriptions of the formulas


def ref_gciql_q_heads(views, s, g, a, layers):
    return [ref_mlp(views, "critic/q", torch.cat([s, g, a], -1), layers, head=e)[:, 0] for e in range(2)]


def ref_gciql_min_q(views, s, g, layers, a):
    return torch.minimum(*ref_gciql_q_heads(views, s, g, a, layers))


def ref_gciql(agent, flat, target_flat, batch, alpha):
    """Per member: L_V (expectile on the target critic), L_Q (online V(s'), frozen), L_π with Q̂ = min Q(s, g_π, â)."""
    cfg = agent.config
    layers = len(cfg.value_hidden) + 1
    online, target = agent.layout.unpack(flat), agent.target_layout.unpack(target_flat)
    rest, actor = [], []
    for m in range(flat.shape[0]):
        on = {k: t[m] for k, t in online.items()}
        tg = {k: t[m] for k, t in target.items()}
        s, s2, a = batch["observations"][m], batch["next_observations"][m], batch["actions"][m]
        gv, gp = batch["value_goals"][m], batch["actor_goals"][m]

        def value(views, s, g):
            return ref_mlp(views, "value/v", torch.cat([s, g], -1), layers)[:, 0]

        u = ref_gciql_min_q(tg, s, gv, layers, a).detach() - value(on, s, gv)
        value_loss = (torch.where(u.detach() < 0, 1 - cfg.expectile, cfg.expectile) * u**2).mean()
        y = (batch["rewards"][m] + cfg.discount * batch["masks"][m] * value(on, s2, gv)).detach()
        q1, q2 = ref_gciql_q_heads(on, s, gv, a, layers)
        critic_loss = ((q1 - y) ** 2 + (q2 - y) ** 2).mean()
        rest.append(value_loss + critic_loss)
        q_of_action = partial(ref_gciql_min_q, stop_gradient(on), s, gp, layers)  # the frozen online critic
        actor.append(ref_ddpgbc_actor_loss(on, s, gp, a, q_of_action, alpha[m], len(cfg.actor_hidden)))
    return torch.stack(rest), torch.stack(actor)


def ref_qrl_step(views, z, a, layers):
    """ẑ' = z + f([z, a])."""
    return z + ref_mlp(views, "dynamics/f", torch.cat([z, a], -1), layers)


def ref_qrl_q(views, z, z_goal, layers, a):
    """Q̂ = −d(z + f([z, a]), z_g)."""
    return -ref_iqe(ref_qrl_step(views, z, a, layers), z_goal, views["value/iqe/alpha_logit"])


def ref_qrl(agent, flat, batch, alpha):
    """Per member: L_val + L_λ + L_dyn and L_π with Q̂ = −d(z + f([z, â]), z_g) on frozen φ, f and p."""
    cfg = agent.config
    layers = len(cfg.value_hidden) + 1
    views = agent.layout.unpack(flat)
    rest, actor, dynamics = [], [], []
    for m in range(flat.shape[0]):
        v = {k: t[m] for k, t in views.items()}
        s, s2, a = batch["observations"][m], batch["next_observations"][m], batch["actions"][m]
        gv, gp = batch["value_goals"][m], batch["actor_goals"][m]
        p = v["value/iqe/alpha_logit"]

        def phi(views, x):
            return ref_mlp(views, "value/phi", x, layers)

        z, z2 = phi(v, s), phi(v, s2)
        d_neg, d_pos = ref_iqe(z, phi(v, gv), p), ref_iqe(z, z2, p)
        pos_loss = (F.relu(d_pos - 1) ** 2).mean()
        lam = torch.exp(v["dual/lambda/log"][0])
        value_loss = (100 * F.softplus(5 - d_neg / 100)).mean() + lam.detach() * pos_loss
        dual_loss = lam * (cfg.dual_margin - pos_loss.detach())
        z_pred = ref_qrl_step(v, z, a, layers)
        dynamics_loss = 0.5 * (ref_iqe(z2, z_pred, p) + ref_iqe(z_pred, z2, p)).mean()
        rest.append(value_loss + dual_loss + dynamics_loss)
        dynamics.append(dynamics_loss)
        sg = stop_gradient(v)  # frozen φ, p and f
        q_of_action = partial(ref_qrl_q, sg, z.detach(), phi(sg, gp), layers)
        actor.append(ref_ddpgbc_actor_loss(v, s, gp, a, q_of_action, alpha[m], len(cfg.actor_hidden)))
    return torch.stack(rest), torch.stack(actor), torch.stack(dynamics)


def ref_crl_q(views, s, g, layers, a):
    """min_e φ_e(s, a) · ψ_e(g) / √d of one member ``[B]``."""
    phi = [ref_mlp(views, "critic/phi", torch.cat([s, a], -1), layers, head=e) for e in range(2)]
    psi = [ref_mlp(views, "critic/psi", g, layers, head=e) for e in range(2)]
    return torch.minimum(*[(phi[e] * psi[e]).sum(-1) / math.sqrt(LATENT) for e in range(2)])


def ref_crl(agent, flat, batch, alpha):
    """Per member: L_Q (sigmoid BCE of the B × B logits against the identity, both heads) and L_π with
    Q̂ = min_e Q_e(s, â, g_π) of the frozen critic. No V."""
    cfg = agent.config
    layers = len(cfg.value_hidden) + 1
    views = agent.layout.unpack(flat)
    rest, actor = [], []
    for m in range(flat.shape[0]):
        v = {k: t[m] for k, t in views.items()}
        s, a, gv, gp = (batch[k][m] for k in ("observations", "actions", "value_goals", "actor_goals"))
        per_head = []
        for e in range(2):
            phi = ref_mlp(v, "critic/phi", torch.cat([s, a], -1), layers, head=e)
            logits = phi @ ref_mlp(v, "critic/psi", gv, layers, head=e).T / math.sqrt(LATENT)
            per_head.append(F.binary_cross_entropy_with_logits(logits, torch.eye(len(s), dtype=logits.dtype)))
        rest.append(torch.stack(per_head).mean())
        q_of_action = partial(ref_crl_q, stop_gradient(v), s, gp, layers)  # the frozen critic
        actor.append(ref_ddpgbc_actor_loss(v, s, gp, a, q_of_action, alpha[m], len(cfg.actor_hidden)))
    return torch.stack(rest), torch.stack(actor)


def setup(name, members=3, dtype=torch.float64, alpha=(0.0, 0.7, 3.0)):
    """A small ddpgbc agent, float64 parameters with actor means large enough that some are clipped, a batch and α."""
    agent = make_agent(name, small_config(name), OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        views = agent.layout.unpack(flat)
        views["actor/pi/mean/w"].mul_(40.0)  # |μ| > 1 on part of the batch: the clip's zero gradient is tested too
        if name == "qrl":
            views["value/iqe/alpha_logit"].copy_(torch.linspace(-0.8, 0.6, members, dtype=dtype).unsqueeze(1))
            views["dual/lambda/log"].copy_(torch.linspace(0.4, -0.3, members, dtype=dtype).unsqueeze(1))
    target = None
    if agent.target_group:
        target = flat[:, agent.layout.group_slice(agent.target_group)].clone()
        target += 0.05 * torch.randn(target.shape, generator=generator, dtype=dtype)
    batch = random_batch(members, BATCH, OBS, ACT, generator, dtype, next_step=0.3 if name == "qrl" else None)
    if name == "gciql":
        success = (torch.rand(members, BATCH, generator=generator) < 0.3).to(dtype)
        batch.update(rewards=success - 1.0, masks=1.0 - success)
    return agent, flat, target, batch, torch.tensor(alpha[:members], dtype=dtype)


def reference(name, agent, flat, target, batch, alpha):
    if name == "gciql":
        return ref_gciql(agent, flat, target, batch, alpha)
    if name == "qrl":
        return ref_qrl(agent, flat, batch, alpha)[:2]
    return ref_crl(agent, flat, batch, alpha)


# ---------------------------------------------------------------- (a) formulas and gradients


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_losses_and_gradients_match_the_reference(name):
    agent, flat, target, batch, alpha = setup(name)
    mean = agent.actor_mean(agent.layout.unpack(flat), batch["observations"], batch["actor_goals"])
    clipped = (mean.abs() > 1).double().mean()
    assert 0.05 < clipped < 0.95, clipped
    loss, info, grad = agent_grad(agent, flat, batch, alpha, target)
    assert ADVANTAGES_KEY not in info and "actor/adv" not in info

    ref_params = flat.detach().clone().requires_grad_(True)
    rest, actor = reference(name, agent, ref_params, target, batch, alpha)
    torch.testing.assert_close(info["actor/loss"], actor.detach(), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(loss, (rest + actor).detach(), rtol=1e-10, atol=1e-12)
    grad_rest, grad_actor = (torch.autograd.grad(t.sum(), ref_params, retain_graph=True)[0] for t in (rest, actor))
    torch.testing.assert_close(grad, grad_rest + grad_actor, rtol=1e-8, atol=1e-10)

    # L_π reaches only the actor (the critic is frozen in it), and the other terms never reach the actor.
    actor_cols = agent.layout.group_slice("actor")
    others = torch.ones(agent.layout.total, dtype=torch.bool)
    others[actor_cols] = False
    assert torch.all(grad_actor[:, others] == 0) and torch.all(grad_rest[:, actor_cols] == 0)
    torch.testing.assert_close(grad[:, actor_cols], grad_actor[:, actor_cols], rtol=1e-8, atol=1e-10)
    torch.testing.assert_close(grad[:, others], grad_rest[:, others], rtol=1e-8, atol=1e-10)
    assert grad_actor[:, actor_cols].abs().sum(1).min() > 0


def test_qrl_dynamics_loss_matches_and_trains_f_phi_and_the_mixing_logit():
    agent, flat, _, batch, alpha = setup("qrl")
    loss, info, grad = agent_grad(agent, flat, batch, alpha)
    _, _, dynamics = ref_qrl(agent, flat, batch, alpha)
    torch.testing.assert_close(info["dynamics/loss"], dynamics, rtol=1e-10, atol=1e-12)
    # Only L_dyn reaches f; it reaches φ and p too: a model f that predicts better changes their gradients.
    ref_params = flat.detach().clone().requires_grad_(True)
    _, _, dynamics = ref_qrl(agent, ref_params, batch, alpha)
    (grad_dyn,) = torch.autograd.grad(dynamics.sum(), ref_params)
    f_cols, value_cols = agent.layout.group_slice("dynamics"), agent.layout.group_slice("value")
    torch.testing.assert_close(grad[:, f_cols], grad_dyn[:, f_cols], rtol=1e-8, atol=1e-10)
    assert grad_dyn[:, value_cols].abs().sum(1).min() > 0
    names = [spec.name for spec in agent.layout.specs]
    alpha_col = sum(agent.layout.sizes[: names.index("value/iqe/alpha_logit")])
    assert (grad_dyn[:, alpha_col] != 0).all()


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_the_actor_parameters_do_not_move_the_other_gradients(name):
    """If L_π leaked into the critic, the critic's gradient would depend on μ, i.e. on the actor's parameters."""
    agent, flat, target, batch, alpha = setup(name)
    actor_cols = agent.layout.group_slice("actor")
    _, _, base = agent_grad(agent, flat, batch, alpha, target)
    shifted = flat.clone()
    shifted[:, actor_cols] *= 1.3
    _, _, other = agent_grad(agent, shifted, batch, alpha, target)
    assert torch.equal(other[:, : actor_cols.start], base[:, : actor_cols.start])
    assert torch.equal(other[:, actor_cols.stop :], base[:, actor_cols.stop :])
    assert not torch.allclose(other[:, actor_cols], base[:, actor_cols])


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_alpha_is_per_member_and_zero_means_no_behaviour_cloning(name):
    # Three identical members (same parameters and batch rows) with α = 0, 1, 2.
    agent, flat, target, batch, _ = setup(name)
    flat = flat[:1].expand_as(flat).clone()
    batch = {k: v[:1].expand_as(v).clone() for k, v in batch.items()}
    if target is not None:
        target = target[:1].expand_as(target).clone()
    alpha = torch.tensor([0.0, 1.0, 2.0], dtype=flat.dtype)
    actor_cols = agent.layout.group_slice("actor")
    _, info, grad = agent_grad(agent, flat, batch, alpha, target)
    g = grad[:, actor_cols]
    # ∇L_π = ∇(Q term) + α ∇(BC term): linear in each member's own α.
    torch.testing.assert_close(g[2] - g[0], 2 * (g[1] - g[0]), rtol=1e-8, atol=1e-12)
    assert not torch.allclose(g[1], g[0])
    torch.testing.assert_close(info["actor/loss"], info["actor/loss"][0] - alpha * info["actor/bc_log_prob"])
    # α = 0: the dataset actions reach the actor through nothing but the BC term.
    moved = dict(batch, actions=-batch["actions"])
    _, _, grad_moved = agent_grad(agent, flat, moved, alpha, target)
    torch.testing.assert_close(grad_moved[0, actor_cols], g[0], rtol=1e-12, atol=1e-14)
    assert not torch.allclose(grad_moved[1, actor_cols], g[1])


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_member_independence(name):
    agent, flat, target, batch, alpha = setup(name, dtype=torch.float32)
    assert_member_independence(agent, flat, batch, alpha, target, atol=1e-5)


def test_advantage_and_goal_score_of_ddpgbc_agents():
    # GCIQL and QRL: the AWR agent's definitions, on the same parameters (the shared groups have the same layout).
    for name in ("gciql", "qrl"):
        agent, flat, _, batch, _ = setup(name, members=2)
        awr = make_agent(name, small_config(name).replace(extractor="awr"), OBS, ACT)
        awr_flat = flat[:, : awr.layout.total]  # QRL's dynamics group is last; GCIQL's layout is the same
        args = (batch["observations"], batch["actions"], batch["next_observations"], batch["actor_goals"])
        views, awr_views = agent.layout.unpack(flat), awr.layout.unpack(awr_flat)
        torch.testing.assert_close(agent.advantage(views, *args), awr.advantage(awr_views, *args))
        torch.testing.assert_close(
            agent.goal_score(views, *args[:1], args[3]), awr.goal_score(awr_views, *args[:1], args[3])
        )
    # CRL without V: the critic logit min_e Q_e(s, a, g), and the policy's value min_e Q_e(s, clip(μ(s, g)), g).
    agent, flat, _, batch, _ = setup("crl", members=2)
    views = agent.layout.unpack(flat)
    s, a, s2, g = (batch[k] for k in ("observations", "actions", "next_observations", "actor_goals"))
    layers = len(agent.config.value_hidden) + 1
    for m in range(2):
        v = {k: t[m] for k, t in views.items()}
        torch.testing.assert_close(agent.advantage(views, s, a, s2, g)[m], ref_crl_q(v, s[m], g[m], layers, a[m]))
        pi = ref_actor_mean(v, s[m], g[m], len(agent.config.actor_hidden)).clamp(-1, 1)
        torch.testing.assert_close(agent.goal_score(views, s, g)[m], ref_crl_q(v, s[m], g[m], layers, pi))


# ---------------------------------------------------------------- (b) layouts


def test_parameter_counts_at_ogbench_sizes():
    counts = {}
    for name in ("gciql", "gcivl", "qrl", "crl"):
        for extractor in ("awr", "ddpgbc") if name != "gcivl" else ("awr",):
            config = agent_class(name).default_config().replace(extractor=extractor)
            agent = make_agent(name, config, 29, 8)
            counts[name, extractor] = agent.layout.total, agent.layout.group_sizes()
    assert counts["crl", "ddpgbc"] == (3_793_416, {"critic": 3_233_792, "actor": 559_624})  # spec §4: no V net
    assert counts["crl", "awr"][0] == 5_406_216
    assert counts["qrl", "ddpgbc"] == (
        2_423_818,
        {"value": 806_401, "dual": 1, "actor": 559_624, "dynamics": 1_057_792},
    )  # spec §3
    assert counts["qrl", "awr"][0] == 1_366_026
    assert counts["gciql", "ddpgbc"] == counts["gciql", "awr"] == (2_245_131, counts["gciql", "awr"][1])
    assert counts["gcivl", "awr"][0] == 1_677_834
    # Only the spec's differences: QRL adds the dynamics group last, CRL drops value/ — the other specs are equal.
    for name, extra in (("qrl", "dynamics"), ("crl", "value")):
        awr, ddpgbc = (make_agent(name, small_config(name).replace(extractor=e), OBS, ACT) for e in ("awr", "ddpgbc"))
        assert [s for s in awr.layout.specs if s.group != extra] == [s for s in ddpgbc.layout.specs if s.group != extra]
        assert extra in (awr.layout.groups if name == "crl" else ddpgbc.layout.groups)


# ---------------------------------------------------------------- (c) configuration


def test_extractor_field_is_validated_serialised_and_optional_in_old_dicts():
    assert AgentConfig().extractor == "awr"
    with pytest.raises(ValueError, match=r"field extractor='dpg' is invalid: must be one of 'awr', 'ddpgbc'"):
        AgentConfig(extractor="dpg")
    config = small_config("crl")
    assert config.to_dict()["extractor"] == "ddpgbc" and AgentConfig.from_dict(config.to_dict()) == config
    old = {k: v for k, v in config.to_dict().items() if k != "extractor"}
    assert AgentConfig.from_dict(old).extractor == "awr"


def test_gcivl_refuses_ddpgbc():
    with pytest.raises(ValueError, match=r"GCIVL supports only AWR .*extractor='ddpgbc'"):
        GCIVL(GCIVL.default_config().replace(extractor="ddpgbc"), OBS, ACT)
    with pytest.raises(ValueError, match="GCIVL supports only AWR"):
        make_agent("gcivl", AgentConfig(extractor="ddpgbc"), OBS, ACT)


# ---------------------------------------------------------------- (d) training


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_training_batched_members_alone_and_in_bfloat16(name, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make_agent(name, small_config(name, batch=32), dataset.obs_dim, dataset.action_dim)
    member = Member(init_seed=7, data_seed=11, learning_rate=1e-3, awr_temperature=0.5)
    others = [Member(1, 101, 1e-2, 0.0), Member(2, 102, 3e-4, 3.0)]
    runs = {}
    for precision in ("float32", "bfloat16"):
        alone = MemberTrainer(agent, dataset, [member], precision=precision)
        batched = MemberTrainer(agent, dataset, [others[0], member, others[1]], precision=precision)
        for trainer in (alone, batched):
            trainer.train(4)
            info = trainer.step()
            assert ADVANTAGES_KEY not in info and trainer.last_actor_advantages is None
            assert all(torch.isfinite(v).all() for v in info.values())
            assert trainer.state.active.all()
        runs[precision] = alone, batched
    fp32_alone, fp32_batched = runs["float32"]
    torch.testing.assert_close(fp32_batched.state.params[1], fp32_alone.state.params[0], rtol=1e-4, atol=1e-5)
    bf16_alone, bf16_batched = runs["bfloat16"]
    bf16_effect = (bf16_alone.state.params[0] - fp32_alone.state.params[0]).abs().max()
    batching_effect = (bf16_batched.state.params[1] - bf16_alone.state.params[0]).abs().max()
    assert bf16_effect > 1e-4  # bfloat16 really changes the member
    assert batching_effect <= 0.01 * bf16_effect, (batching_effect, bf16_effect)


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_training_alpha_changes_only_the_actor(name, goal_dataset_factory):
    """Two members with the same seeds and learning rate, α = 0 and α = 3: the critic side never sees the actor, so
    it trains identically; the actors differ."""
    dataset = goal_dataset_factory()
    agent = make_agent(name, small_config(name, batch=32), dataset.obs_dim, dataset.action_dim)
    trainer = MemberTrainer(agent, dataset, [Member(3, 4, 1e-3, 0.0), Member(3, 4, 1e-3, 3.0)])
    trainer.train(4)
    params, actor_cols = trainer.state.params, agent.layout.group_slice("actor")
    others = torch.ones(agent.layout.total, dtype=torch.bool)
    others[actor_cols] = False
    torch.testing.assert_close(params[0, others], params[1, others], rtol=1e-6, atol=1e-7)
    assert (params[0, actor_cols] - params[1, actor_cols]).abs().max() > 1e-4


@pytest.mark.parametrize("name", DDPGBC_AGENTS)
def test_bfloat16_keeps_the_actor_loss_scores_and_gradients_float32(name, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make_agent(name, small_config(name, width=32, batch=32), dataset.obs_dim, dataset.action_dim)
    low = agent.with_precision("bfloat16")
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 0.3), Member(1, 1, 1e-3, 1.0)])
    batch = trainer.sampler.sample(32)
    params = trainer.state.params.detach().clone().requires_grad_(True)
    views = agent.layout.unpack(params)
    target = agent.target_layout.unpack(trainer.state.target) if agent.target_group else None
    alpha = torch.tensor([0.3, 1.0])
    loss, info = low.losses(views, target, batch, alpha)
    assert loss.dtype == torch.float32 and all(v.dtype == torch.float32 for v in info.values())
    (grad,) = torch.autograd.grad(loss.sum(), params)
    assert grad.dtype == torch.float32 and torch.isfinite(grad).all()
    reference, reference_info = agent.losses(views, target, batch, alpha)
    assert not torch.equal(loss, reference)
    torch.testing.assert_close(info["actor/loss"], reference_info["actor/loss"], rtol=0.05, atol=0.02)
    args = (batch["observations"], batch["actions"], batch["next_observations"], batch["actor_goals"])
    assert low.advantage(views, *args).dtype == torch.float32
    assert low.goal_score(views, batch["observations"], batch["actor_goals"]).dtype == torch.float32


def test_diagnostics_of_a_ddpgbc_member_leave_the_awr_only_ones_out(goal_dataset_factory):
    from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches
    from gcrl_hpo.training.diagnostics import compute_diagnostics

    dataset = goal_dataset_factory()
    results = {}
    for extractor in ("awr", "ddpgbc"):
        config = (
            agent_class("gciql")
            .default_config()
            .replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=32, extractor=extractor)
        )
        agent = make_agent("gciql", config, dataset.obs_dim, dataset.action_dim)
        probe = DiagnosticBatches.build(dataset, config.sampling, batch_size=16, num_batches=2, num_negatives=8)
        results[extractor] = compute_diagnostics(agent, agent.layout.init([0], "cpu"), probe, [3.0]).scalars
    for name in ("fr_auc", "gap", "mrr"):  # same networks, same advantage: the same goal discrimination
        assert results["ddpgbc"][name] == pytest.approx(results["awr"][name]) and np.isfinite(results["awr"][name])
    for name in ("ess", "top5", "saturation"):
        assert np.isfinite(results["awr"][name]).all() and np.isnan(results["ddpgbc"][name]).all()
