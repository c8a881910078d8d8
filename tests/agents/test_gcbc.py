"""GCBC: the behaviour-cloning loss against a plain transcription of OGBench's, no α, no value, member independence,
parameter counts, and a short training run."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_reference import agent_grad, assert_member_independence, random_batch, ref_actor_mean, train_smoke

from gcrl_hpo.agents.base import NoValueError
from gcrl_hpo.agents.gcbc import GCBC
from gcrl_hpo.agents.registry import AGENTS, make_agent
from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.training.train import Member, MemberTrainer

OBS, ACT, BATCH = 5, 3, 12
CONFIG = GCBC.default_config().replace(actor_hidden=(16, 16), batch_size=16)


def ref_bc_loss(views, obs, goals, actions, num_hidden):
    """OGBench's GCBC actor loss of one member: −mean log N(a; μ(s, g), I), summed over action dimensions."""
    mean = ref_actor_mean(views, obs, goals, num_hidden)
    return -torch.distributions.Normal(mean, torch.ones_like(mean)).log_prob(actions).sum(-1).mean()


def setup(members=3, dtype=torch.float64):
    agent = GCBC(CONFIG, OBS, ACT)
    flat = agent.layout.init(list(range(members))).to(dtype)
    batch = random_batch(members, BATCH, OBS, ACT, torch.Generator().manual_seed(4), dtype)
    return agent, flat, batch, torch.tensor([0.0, 3.0, 10.0][:members], dtype=dtype)


def test_registered_defaults_and_no_value():
    assert AGENTS["gcbc"] is GCBC and not GCBC.has_value and not GCBC.uses_temperature
    cfg = GCBC.default_config()
    assert cfg.awr_temperature == 0.0
    s = cfg.sampling
    assert (s.actor_p_curgoal, s.actor_p_trajgoal, s.actor_p_randomgoal, s.actor_geom_sample) == (0, 1, 0, False)
    agent = make_agent("gcbc", None, 29, 8)
    assert agent.target_layout is None
    assert agent.layout.group_sizes() == {"actor": 559_624}  # OGBench's GCBC actor at 512×3, obs 29, act 8
    with pytest.raises(NoValueError, match="no value"):
        agent.goal_score(agent.layout.unpack(agent.layout.init([0])), torch.zeros(1, 2, 29), torch.zeros(1, 2, 29))


def test_loss_and_gradient_match_the_transcription_and_ignore_alpha():
    agent, flat, batch, temperature = setup()
    loss, info, grad = agent_grad(agent, flat, batch, temperature)
    params = flat.detach().clone().requires_grad_(True)
    views = agent.layout.unpack(params)
    ref = torch.stack(
        [
            ref_bc_loss(
                {k: t[m] for k, t in views.items()},
                batch["observations"][m],
                batch["actor_goals"][m],
                batch["actions"][m],
                len(CONFIG.actor_hidden),
            )
            for m in range(flat.shape[0])
        ]
    )
    torch.testing.assert_close(loss, ref.detach(), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(info["actor/loss"], ref.detach(), rtol=1e-12, atol=1e-12)
    ref.sum().backward()
    torch.testing.assert_close(grad, params.grad, rtol=1e-10, atol=1e-12)
    # α changes nothing: the same loss and gradient with other temperatures
    loss_other, _, grad_other = agent_grad(agent, flat, batch, temperature * 7 + 1)
    assert torch.equal(loss_other, loss) and torch.equal(grad_other, grad)


def test_member_independence():
    agent, flat, batch, temperature = setup(members=3)
    assert_member_independence(agent, flat, batch, temperature)


def test_training_smoke_and_members_differing_only_in_alpha_train_alike(walk_dataset_factory):
    walk = walk_dataset_factory(OBS, ACT)
    # actions a function of the state, so there is something to clone
    actions = np.tanh(3 * walk.observations[:, :ACT]).astype(np.float32)
    dataset = GoalDataset(walk.observations, actions, walk.terminals, walk.valids, source="synthetic")
    agent = make_agent("gcbc", CONFIG.replace(batch_size=32), OBS, ACT)
    train_smoke(agent, dataset, steps=40, falls=("actor/loss", "actor/mse"))
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 0.0), Member(0, 0, 1e-3, 30.0)])
    trainer.train(5)
    assert torch.equal(trainer.state.params[0], trainer.state.params[1])
