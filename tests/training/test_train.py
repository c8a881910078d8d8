"""The batched member trainer: member independence, divergence freezing, target EMA, learning-rate handling."""

from __future__ import annotations

import pytest
import torch

from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.training.chunks import member_chunk_size, saved_elements
from gcrl_hpo.training.train import Member, MemberTrainer

TINY = GCIVL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=32)


def tiny_agent(dataset):
    return make_agent("gcivl", TINY, dataset.obs_dim, dataset.action_dim)


def test_a_member_trains_the_same_alone_and_inside_a_batch(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    target_member = Member(init_seed=7, data_seed=11, learning_rate=1e-3, awr_temperature=5.0)
    others = [Member(i, 100 + i, lr, alpha) for i, (lr, alpha) in enumerate([(1e-2, 0.0), (3e-5, 30.0), (3e-4, 1.0)])]
    alone = MemberTrainer(agent, dataset, [target_member])
    batched = MemberTrainer(agent, dataset, [others[0], target_member, *others[1:]])
    alone.train(10)
    batched.train(10)
    torch.testing.assert_close(batched.state.params[1], alone.state.params[0], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(batched.state.target[1], alone.state.target[0], rtol=1e-4, atol=1e-5)
    assert not torch.allclose(batched.state.params[0], batched.state.params[1])


def test_member_chunks_give_the_same_training_as_one_pass(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    members = [Member(i, 50 + i, lr, alpha) for i, (lr, alpha) in enumerate([(1e-2, 0.0), (3e-4, 3.0), (1e-3, 30.0)])]
    members += [Member(9, 9, 1e6, 30.0), Member(4, 4, 3e-3, 10.0)]  # one diverges
    whole = MemberTrainer(agent, dataset, members, member_chunk=None)
    chunked = MemberTrainer(agent, dataset, members, member_chunk=2)
    assert [c.stop - c.start for c in chunked._chunks] == [2, 1, 2] and len(whole._chunks) == 1
    logged = []
    whole.train(12)
    chunked.train(12, log_every=12, callback=lambda _, info: logged.append(info))
    assert chunked.state.diverged_at.tolist() == whole.state.diverged_at.tolist() and chunked.state.diverged_at[3] > 0
    torch.testing.assert_close(chunked.state.params, whole.state.params, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(chunked.state.target, whole.state.target, rtol=1e-4, atol=1e-5)
    assert logged[0]["loss"].shape == (5,) and chunked.last_actor_advantages.shape == (5, TINY.batch_size)
    # "auto" on a CPU: chunks of about 9·2^20 elements the losses save, never more than M
    assert MemberTrainer(agent, dataset, members).member_chunk == min(5, (9 << 20) // saved_elements(agent))
    with pytest.raises(ValueError, match="member_chunk"):
        MemberTrainer(agent, dataset, members, member_chunk=0)


def test_non_finite_member_is_frozen_and_the_others_go_on(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    members = [Member(i, i, 1e-3, 3.0) for i in range(3)]
    trainer = MemberTrainer(agent, dataset, members)
    trainer.train(3)
    actor = agent.layout.group_slice("actor")
    with torch.no_grad():
        trainer.state.params[1, actor] *= 1e30  # finite parameters whose loss overflows to inf
    frozen_params = trainer.state.params[1].clone()
    frozen_moment = trainer.state.adam.exp_avg[1].clone()
    before = trainer.state.params[[0, 2]].clone()
    trainer.train(4)
    assert trainer.state.diverged_at.tolist() == [-1, 3, -1]
    assert trainer.state.steps.tolist() == [7, 3, 7]
    assert torch.equal(trainer.state.params[1], frozen_params)
    assert torch.equal(trainer.state.adam.exp_avg[1], frozen_moment)
    assert torch.isfinite(trainer.state.params[[0, 2]]).all()
    assert not torch.equal(trainer.state.params[[0, 2]], before)


def test_real_divergence_at_a_huge_learning_rate_is_recorded_not_raised(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 3.0), Member(0, 0, 1e6, 30.0)])
    trainer.train(20)
    assert trainer.state.diverged_at[0] == -1 and trainer.state.steps[0] == 20
    assert 0 < trainer.state.diverged_at[1] < 20
    assert trainer.state.steps[1] == trainer.state.diverged_at[1]


def test_target_network_is_an_ema_of_the_pre_step_parameters(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-2, 3.0)])
    value = agent.layout.group_slice("value")
    old_params = trainer.state.params[:, value].clone()
    old_target = trainer.state.target.clone()
    assert torch.equal(old_params, old_target), "the target starts as an exact copy"
    trainer.train(1)
    trainer.train(1)
    # second step: target = τ·θ_before_step2 + (1 − τ)·target_after_step1
    tau = TINY.tau
    assert not torch.equal(trainer.state.params[:, value], old_params)
    fresh = MemberTrainer(agent, dataset, [Member(0, 0, 1e-2, 3.0)])
    fresh.train(1)
    params_after_1 = fresh.state.params[:, value].clone()
    target_after_1 = fresh.state.target.clone()
    torch.testing.assert_close(target_after_1, old_target)  # θ_before_step1 == target, so EMA leaves it
    expected = tau * params_after_1 + (1 - tau) * target_after_1
    torch.testing.assert_close(trainer.state.target, expected, rtol=1e-6, atol=1e-7)


def test_learning_rate_zero_member_does_not_move(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-30, 3.0), Member(0, 0, 1e-3, 3.0)])
    start = trainer.state.params.clone()
    trainer.train(5)
    torch.testing.assert_close(trainer.state.params[0], start[0], rtol=0, atol=1e-20)
    assert (trainer.state.params[1] - start[1]).abs().max() > 1e-4


@pytest.mark.slow
def test_compiled_step_matches_the_eager_step(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = tiny_agent(dataset)
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 1, 1e-2, 20.0)]
    eager = MemberTrainer(agent, dataset, members)
    compiled = MemberTrainer(agent, dataset, members, compile=True)
    eager.train(3)
    compiled.train(3)
    torch.testing.assert_close(compiled.state.params, eager.state.params, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(compiled.state.target, eager.state.target, rtol=1e-4, atol=1e-5)
    assert compiled.state.steps.tolist() == [3, 3]


def test_saved_elements_are_what_autograd_keeps_of_one_member_and_auto_chunks_hold_9_times_2_to_the_20():
    config = GCIVL.default_config().replace(value_hidden=(256, 256), actor_hidden=(256, 256), batch_size=256)
    agent = make_agent("gcivl", config, 29, 8)
    per_member = saved_elements(agent)
    assert 1_400_000 < per_member < 1_800_000  # V's two heads on B rows and the actor, with their inputs
    cpu = torch.device("cpu")
    assert member_chunk_size("auto", 16, cpu, agent) == (9 << 20) // per_member == 5
    assert member_chunk_size("auto", 3, cpu, agent) == 3 and member_chunk_size("auto", 1, cpu, agent) == 1
    wide = make_agent("gcivl", config.replace(batch_size=8192), 29, 8)
    assert member_chunk_size("auto", 16, cpu, wide) == 2  # 1 by the elements, but never below two members
    assert member_chunk_size("auto", 16, torch.device("cuda"), agent) == 16
    # the flat parameters (one storage, P elements) and activations that grow with the batch, exactly
    double = saved_elements(make_agent("gcivl", config.replace(batch_size=512), 29, 8))
    assert double - agent.layout.total == 2 * (per_member - agent.layout.total)
