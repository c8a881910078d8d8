"""Shared by the agent tests: independent plain-PyTorch references, and the helpers every agent's tests run.

The references re-implement one member at a time with plain tensor ops (no batched layout code), so they check the
batched agents independently. A plain module, not a conftest: the test files import it by name
(``from agent_reference import ref_mlp``), which works because tests/agents has no ``__init__.py`` and pytest puts the
folder on ``sys.path``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gcrl_hpo.training.train import Member, MemberTrainer

# ---------------------------------------------------------------- independent references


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
    """AWR actor loss of one member: −mean(min(exp(α·sg(A)), w_max) · log N(a; π(s, g), I))."""
    features = ref_mlp(
        views, "actor/pi", torch.cat([obs, goals], -1), num_hidden, layer_norm=False, activate_final=True
    )
    mean = features @ views["actor/pi/mean/w"] + views["actor/pi/mean/b"]
    log_prob = torch.distributions.Normal(mean, torch.ones_like(mean)).log_prob(actions).sum(-1)
    weight = torch.clamp(torch.exp(alpha * adv.detach()), max=w_max)
    return -(weight * log_prob).mean()


def ref_actor_mean(views, obs, goals, num_hidden):
    """μ(s, g) of one member: GELU trunk without LayerNorm, then the linear mean head."""
    features = ref_mlp(
        views, "actor/pi", torch.cat([obs, goals], -1), num_hidden, layer_norm=False, activate_final=True
    )
    return features @ views["actor/pi/mean/w"] + views["actor/pi/mean/b"]


def ref_ddpgbc_actor_loss(views, obs, goals, actions, q_of_action, alpha, num_hidden):
    """DDPG+BC actor loss of one member (spec §0): â = clip(μ, −1, 1), Q̂ = ``q_of_action(â)`` (the caller's critic on
    stop-gradient parameters), ``−mean(Q̂) / sg(mean|Q̂| + 1e-6) − α · mean(log N(a; μ, I))``."""
    mean = ref_actor_mean(views, obs, goals, num_hidden)
    q = q_of_action(torch.clamp(mean, -1.0, 1.0))
    log_prob = torch.distributions.Normal(mean, torch.ones_like(mean)).log_prob(actions).sum(-1)
    return -q.mean() / (q.abs().mean() + 1e-6).detach() - alpha * log_prob.mean()


def stop_gradient(views):
    """sg(θ) of every view of one member."""
    return {k: t.detach() for k, t in views.items()}


def ref_iqe(zx, zy, alpha_logit, per_component=8):
    """IQE d(x, y) of one member by the endpoint sweep: for each component, sort the 2n endpoints of the non-empty
    intervals [x_j, y_j] (x_j < y_j), count open intervals with a cumulative sum, and add up the gaps between
    consecutive endpoints where the count is positive; then α_m·mean_k + (1 − α_m)·max_k with α_m = sigmoid(p).
    ``zx``, ``zy``: ``[N, latent]``; differentiable through the sort."""
    x, y = zx.unflatten(-1, (-1, per_component)), zy.unflatten(-1, (-1, per_component))  # [N, K, n]
    nonempty = (x < y).to(x.dtype)
    points, order = torch.cat([x, y], -1).sort(dim=-1)
    open_count = torch.cat([nonempty, -nonempty], -1).gather(-1, order).cumsum(-1)
    lengths = ((points[..., 1:] - points[..., :-1]) * (open_count[..., :-1] > 0.5)).sum(-1)  # [N, K]
    alpha = torch.sigmoid(alpha_logit.reshape(()))
    return alpha * lengths.mean(-1) + (1 - alpha) * lengths.max(-1).values


# ---------------------------------------------------------------- batches and gradients


def random_batch(members, batch_size, obs_dim, act_dim, generator, dtype=torch.float64, next_step=None):
    """A ``[members, batch_size, ...]`` batch of Gaussian states and goals, uniform actions in [−1, 1], zero rewards
    and unit masks. ``next_step``: next states are ``s + next_step · noise`` (near s) instead of independent draws.

    Draws from ``generator`` in a fixed order (s, a, s', value goals, actor goals), so callers may draw before or after.
    """

    def obs():
        return torch.randn(members, batch_size, obs_dim, generator=generator, dtype=dtype)

    s = obs()
    actions = torch.rand(members, batch_size, act_dim, generator=generator, dtype=dtype) * 2 - 1
    next_observations = obs() if next_step is None else s + next_step * obs()
    return {
        "observations": s,
        "actions": actions,
        "next_observations": next_observations,
        "value_goals": obs(),
        "actor_goals": obs(),
        "rewards": torch.zeros(members, batch_size, dtype=dtype),
        "masks": torch.ones(members, batch_size, dtype=dtype),
    }


def agent_grad(agent, flat, batch, temperature, target=None):
    """The agent's per-member losses ``[M]``, info and the gradient of their sum w.r.t. a copy of ``flat``."""
    params = flat.detach().clone().requires_grad_(True)
    target_views = None if target is None else agent.target_layout.unpack(target)
    loss, info = agent.losses(agent.layout.unpack(params), target_views, batch, temperature)
    loss.sum().backward()
    return loss.detach(), info, params.grad


def assert_member_independence(agent, flat, batch, temperature, target=None, atol=1e-6):
    """Each member alone gives the loss, info and gradient it gets in the batch (rtol 1e-5, grads 1e-4)."""
    loss, info, grad = agent_grad(agent, flat, batch, temperature, target)
    for m in range(flat.shape[0]):
        one = {k: v[m : m + 1] for k, v in batch.items()}
        target_m = None if target is None else target[m : m + 1]
        loss_m, info_m, grad_m = agent_grad(agent, flat[m : m + 1], one, temperature[m : m + 1], target_m)
        torch.testing.assert_close(loss_m, loss[m : m + 1], rtol=1e-5, atol=atol)
        for key in info:
            torch.testing.assert_close(info_m[key], info[key][m : m + 1], rtol=1e-5, atol=atol)
        torch.testing.assert_close(grad_m, grad[m : m + 1], rtol=1e-4, atol=atol)


# ---------------------------------------------------------------- training smoke


def train_smoke(agent, dataset, steps=30, falls=()):
    """Train two members for ``steps`` steps, logging every step; check every logged value is finite, both members
    stayed active for all the steps, and each key in ``falls`` fell: the mean of its last five logged values is below
    that of its first five, for every member. Returns the trainer and the log stacked as ``{key: [steps, M]}``."""
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 1, 3e-3, 0.5)]
    trainer = MemberTrainer(agent, dataset, members)
    history = []
    trainer.train(
        steps, log_every=1, callback=lambda step, info: history.append({k: v.clone() for k, v in info.items()})
    )
    stacked = {k: torch.stack([h[k] for h in history]) for k in history[0]}  # [steps, M]
    for key, values in stacked.items():
        assert torch.isfinite(values).all(), key
    assert trainer.state.active.all()
    assert (trainer.state.steps == steps).all()
    for key in falls:
        values = stacked[key]
        assert (values[-5:].mean(0) < values[:5].mean(0)).all(), key
    return trainer, stacked
