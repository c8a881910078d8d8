"""Per-member hyperparameters (Member.hyper): a member trained inside a batch of members with other values matches
the same member trained alone by an agent whose config has its value; a batch where no member carries a field computes
exactly what it computed before per-member values existed.

Tolerances. "Alone vs in a batch" compares two different float computations of the same numbers: the batched model's
matrix products run over other member counts (rounding may differ in the last bits), and a per-member value is a
float32 tensor where the config's is a Python float (e.g. the expectile weight ``1 − κ`` is rounded from float64 on
one side and computed in float32 on the other: 1 ulp). Over a handful of Adam steps these last-bit differences stay
around 1e-6 of the parameters, so the comparisons use the trainer tests' ``rtol=1e-4, atol=1e-5``; each test also
checks that the field's other value moves the parameters by far more than that, so a member that ignored its own value
(or read another member's) would fail.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gcrl_hpo.agents.awr import awr_weights
from gcrl_hpo.agents.hyper import MEMBER_HYPER_FIELDS, config_value, member_config, normalise_hyper
from gcrl_hpo.agents.registry import AGENTS, make_agent
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches
from gcrl_hpo.training.diagnostics import compute_diagnostics
from gcrl_hpo.training.train import Member, MemberTrainer

RTOL, ATOL = 1e-4, 1e-5
STEPS = 6


@pytest.fixture
def dataset(walk_dataset_factory):
    return walk_dataset_factory(4, 2)


def tiny_config(agent: str):
    sizes = dict(actor_hidden=(32, 32), value_hidden=(32, 32), batch_size=32, latent_dim=16)
    return AGENTS[agent].default_config().replace(**sizes)


def trainer(agent_name, config, dataset, members, **kwargs):
    agent = make_agent(agent_name, config, dataset.obs_dim, dataset.action_dim)
    return MemberTrainer(agent, dataset, members, **kwargs)


def check_alone_matches_batch(dataset, agent_name, field, value, other_values, lr=1e-3, alpha=3.0, config=None):
    """Member (5, 9) with ``field = value`` between members with ``other_values``, versus it alone with the config's
    ``field = value``; and versus the same member alone with the default value (must differ)."""
    config = config or tiny_config(agent_name)
    target = Member(5, 9, lr, alpha, hyper=((field, value),))
    others = [Member(i, 20 + i, lr, alpha, hyper=((field, v),)) for i, v in enumerate(other_values)]
    batched = trainer(agent_name, config, dataset, [others[0], target, *others[1:]])
    alone_config = member_config(config, {field: value})
    assert config_value(alone_config, field) == value
    alone = trainer(agent_name, alone_config, dataset, [Member(5, 9, lr, alpha)])
    default = trainer(agent_name, config, dataset, [Member(5, 9, lr, alpha)])
    assert field in batched.hyper and batched.hyper[field].tolist() == pytest.approx(
        [other_values[0], value, *other_values[1:]], rel=1e-6
    )
    for t in (batched, alone, default):
        t.train(STEPS)
    torch.testing.assert_close(batched.state.params[1], alone.state.params[0], rtol=RTOL, atol=ATOL)
    if batched.state.target is not None:
        torch.testing.assert_close(batched.state.target[1], alone.state.target[0], rtol=RTOL, atol=ATOL)
    gap = (default.state.params[0] - alone.state.params[0]).abs().max().item()
    assert gap > 50 * ATOL, f"{field}={value} hardly changes training ({gap:.2e}): the test could not fail"
    return batched, alone


# ---------------------------------------------------------------------------------------------------------- Member


def test_member_hyper_is_normalised_and_validated():
    m = Member(0, 0, 1e-3, 3.0, hyper=[["w_max", 50], ("expectile", 0.7)])  # JSON lists, any order
    assert m.hyper == (("expectile", 0.7), ("w_max", 50.0))
    assert m == Member(0, 0, 1e-3, 3.0, hyper={"w_max": 50.0, "expectile": 0.7})
    assert m != Member(0, 0, 1e-3, 3.0)
    assert Member(0, 0, 1e-3, 3.0).hyper == ()
    assert isinstance(m.hyper[1][1], float) and m.hyper_dict() == {"expectile": 0.7, "w_max": 50.0}
    with pytest.raises(ValueError, match=r"\['bogus', 'learning_rate'\]"):
        Member(0, 0, 1e-3, 3.0, hyper=(("bogus", 1.0), ("learning_rate", 1.0), ("tau", 0.1)))
    with pytest.raises(ValueError, match="more than once"):
        Member(0, 0, 1e-3, 3.0, hyper=(("tau", 0.1), ("tau", 0.2)))
    with pytest.raises(ValueError, match="real number"):
        Member(0, 0, 1e-3, 3.0, hyper=(("tau", "0.1"),))
    assert normalise_hyper(None) == ()
    assert len(MEMBER_HYPER_FIELDS) == 13  # … and HIQL's high_alpha, low_alpha


def test_member_values_are_validated_like_config_values(dataset):
    config = tiny_config("gcivl")
    with pytest.raises(ValueError, match="expectile"):
        trainer("gcivl", config, dataset, [Member(0, 0, 1e-3, 3.0, hyper=(("expectile", 1.5),))])
    with pytest.raises(ValueError, match="sum to 1"):
        trainer("gcivl", config, dataset, [Member(0, 0, 1e-3, 3.0, hyper=(("sampling.value_p_curgoal", 0.5),))])


# ------------------------------------------------------------------------------------------ alone == in a batch


@pytest.mark.parametrize("agent_name", ["gciql", "gcivl"])
def test_expectile_per_member(dataset, agent_name):
    check_alone_matches_batch(dataset, agent_name, "expectile", 0.6, [0.9, 0.95, 0.75])


def test_discount_per_member_gciql(dataset):
    # GCIQL's target y = r + γ m V(s') and its value goals at geometric offsets Geom(1 − γ) both use γ.
    check_alone_matches_batch(dataset, "gciql", "discount", 0.8, [0.99, 0.9])


def test_discount_per_member_gcivl(dataset):
    check_alone_matches_batch(dataset, "gcivl", "discount", 0.8, [0.99, 0.95])


def test_tau_per_member(dataset):
    batched, alone = check_alone_matches_batch(dataset, "gcivl", "tau", 0.3, [0.005, 1.0])
    # τ = 1 copies the pre-step parameters into the target: independent check of the per-member EMA row.
    assert batched.state.target.shape[0] == 3


@pytest.mark.parametrize("agent_name", ["gcivl", "gciql", "crl", "qrl"])
def test_w_max_per_member(dataset, agent_name):
    # α = 30 puts many weights exp(α A) above the low ceiling, so w_max = 1.05 changes the actor's loss.
    check_alone_matches_batch(dataset, agent_name, "w_max", 1.05, [100.0, 3.0], alpha=30.0)


def test_dual_margin_per_member_qrl(dataset):
    check_alone_matches_batch(dataset, "qrl", "dual_margin", 2.0, [0.05, 0.5], lr=3e-3)


def test_goal_probabilities_per_member(dataset):
    config = tiny_config("gciql")
    probs = {"sampling.value_p_curgoal": 0.6, "sampling.value_p_trajgoal": 0.1, "sampling.value_p_randomgoal": 0.3}
    target = Member(5, 9, 1e-3, 3.0, hyper=probs)
    others = [
        Member(1, 21, 1e-3, 3.0),  # the config's 0.2 / 0.5 / 0.3
        Member(2, 22, 1e-3, 3.0, hyper={"sampling.value_p_curgoal": 0.0, "sampling.value_p_trajgoal": 0.7}),
    ]
    batched = trainer("gciql", config, dataset, [others[0], target, others[1]])
    sampling = GoalSamplingConfig(**{**config.sampling.__dict__, **{k[9:]: v for k, v in probs.items()}})
    alone = trainer("gciql", config.replace(sampling=sampling), dataset, [Member(5, 9, 1e-3, 3.0)])
    default = trainer("gciql", config, dataset, [Member(5, 9, 1e-3, 3.0)])
    # The batches themselves: member 1's are exactly the lone member's; member 0's the default one's.
    batch_b, batch_a = batched.sampler.sample(32), alone.sampler.sample(32)
    batch_d = default.sampler.sample(32)
    for key in batch_a:
        assert torch.equal(batch_b[key][1], batch_a[key][0]), key
        assert torch.equal(
            batch_b[key][0],
            MemberTrainer(default.agent, dataset, [Member(1, 21, 1e-3, 3.0)]).sampler.sample(32)[key][0],
        ), key
    assert not torch.equal(batch_a["value_goals"][0], batch_d["value_goals"][0])
    assert batch_b["masks"][1].mean() < 0.6 < batch_b["masks"][0].mean()  # p_cur 0.6 vs 0.2: masks = 1 − [j_v = i]
    for t in (batched, alone, default):
        t.train(STEPS)
    torch.testing.assert_close(batched.state.params[1], alone.state.params[0], rtol=RTOL, atol=ATOL)
    assert (default.state.params[0] - alone.state.params[0]).abs().max() > 50 * ATOL


# ------------------------------------------------------------------------------- no per-member value: unchanged


@pytest.mark.parametrize("agent_name", ["gciql", "gcivl", "qrl", "crl"])
def test_without_hyper_the_losses_get_no_hyper_and_training_is_bit_identical(dataset, agent_name):
    """A batch whose members carry nothing calls the losses without ``hyper`` and the sampler without per-member
    configs: the code path of before. Members carrying fields the agent computes exactly (``w_max`` is a min, τ a
    float32 product either way) at the config's own values, or fields it does not read, give the same bits."""
    config = tiny_config(agent_name)
    members = [Member(0, 3, 1e-3, 3.0), Member(1, 4, 3e-4, 10.0)]
    plain = trainer(agent_name, config, dataset, members)
    calls = []
    losses = plain.compute_agent.losses

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return losses(*args, **kwargs)

    plain.compute_agent.losses = spy
    assert plain.hyper == {} and plain.sampler.member_configs is None
    unread = "dual_margin" if agent_name != "qrl" else "expectile"
    same = {"w_max": config.w_max, "tau": config.tau, unread: 0.5}
    carrying = trainer(
        agent_name,
        config,
        dataset,
        [Member(m.init_seed, m.data_seed, m.learning_rate, m.awr_temperature, hyper=same) for m in members],
    )
    plain.train(STEPS)
    carrying.train(STEPS)
    assert calls and all(kw == {} for kw in calls)
    assert torch.equal(plain.state.params, carrying.state.params)
    if plain.state.target is not None:
        assert torch.equal(plain.state.target, carrying.state.target)
    assert torch.equal(plain.state.adam.exp_avg_sq, carrying.state.adam.exp_avg_sq)


def test_chunked_members_with_hyper_match_one_pass(dataset):
    config = tiny_config("gcivl")
    members = [
        Member(i, 30 + i, 1e-3, 3.0, hyper={"expectile": e, "w_max": w})
        for i, (e, w) in enumerate([(0.6, 2.0), (0.9, 100.0), (0.7, 1.1), (0.95, 5.0), (0.8, 50.0)])
    ]
    whole = trainer("gcivl", config, dataset, members, member_chunk=None)
    chunked = trainer("gcivl", config, dataset, members, member_chunk=2)
    whole.train(STEPS)
    chunked.train(STEPS)
    torch.testing.assert_close(chunked.state.params, whole.state.params, rtol=RTOL, atol=ATOL)


def test_bfloat16_trainer_with_hyper(dataset):
    config = tiny_config("gciql")
    members = [
        Member(0, 1, 1e-3, 3.0, hyper={"expectile": 0.6, "discount": 0.9, "w_max": 2.0, "tau": 0.1}),
        Member(0, 1, 1e-3, 3.0),
    ]
    t = trainer("gciql", config, dataset, members, precision="bfloat16")
    t.train(STEPS)
    assert torch.isfinite(t.state.params).all() and t.state.steps.tolist() == [STEPS, STEPS]
    assert (t.state.params[0] - t.state.params[1]).abs().max() > 1e-4  # same seeds, different values


@pytest.mark.slow
def test_compiled_step_with_hyper_matches_eager(dataset):
    config = tiny_config("gcivl")
    members = [
        Member(0, 1, 1e-3, 3.0, hyper={"expectile": 0.6, "w_max": 2.0, "tau": 0.05, "discount": 0.9}),
        Member(1, 2, 1e-3, 10.0),
    ]
    eager = trainer("gcivl", config, dataset, members)
    compiled = trainer("gcivl", config, dataset, members, compile=True)
    eager.train(3)
    compiled.train(3)
    # Fused kernels round differently; Adam's normalised update turns a last-bit gradient difference of a parameter
    # whose gradient is near 0 into up to ~lr/10 of movement, hence atol 1e-4 (lr 1e-3) on a few of 8840 entries.
    torch.testing.assert_close(compiled.state.params, eager.state.params, rtol=RTOL, atol=1e-4)
    torch.testing.assert_close(compiled.state.target, eager.state.target, rtol=RTOL, atol=1e-4)
    assert not torch.allclose(compiled.state.params[0], compiled.state.params[1])


# ---------------------------------------------------------------------------------------------------- w_max


def test_awr_weights_per_member_ceiling():
    adv = torch.tensor([[0.0, 1.0, 3.0], [0.0, 1.0, 3.0]])
    w = awr_weights(adv, torch.tensor([1.0, 1.0]), torch.tensor([[2.0], [10.0]]))
    e = torch.exp(adv[0])
    torch.testing.assert_close(w, torch.stack([e.clamp(max=2.0), e.clamp(max=10.0)]))
    assert torch.equal(awr_weights(adv, torch.ones(2), 5.0), torch.exp(adv).clamp(max=5.0))


def test_diagnostics_take_a_per_member_w_max(dataset):
    config = tiny_config("gcivl")
    agent = make_agent("gcivl", config, dataset.obs_dim, dataset.action_dim)
    t = MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 30.0), Member(0, 0, 1e-3, 30.0)])
    t.train(3)
    batches = DiagnosticBatches.build(dataset, config.sampling, batch_size=32, num_batches=2)
    params, alpha = t.state.params, t.temperatures
    per_member = compute_diagnostics(agent, params, batches, alpha, w_max=torch.tensor([1.5, 100.0]))
    low = compute_diagnostics(agent, params, batches, alpha, w_max=1.5)
    high = compute_diagnostics(agent, params, batches, alpha, w_max=np.array([100.0, 100.0]))
    for name in ("ess", "top5", "saturation"):
        assert per_member.scalars[name][0] == low.scalars[name][0]
        assert per_member.scalars[name][1] == high.scalars[name][1]
    assert per_member.scalars["saturation"][0] != per_member.scalars["saturation"][1]
    assert isinstance(low.w_max, float) and per_member.w_max.tolist() == [1.5, 100.0]
    assert per_member.select([1]).w_max.tolist() == [100.0]
    assert per_member.arrays()["w_max"].tolist() == [1.5, 100.0] and low.arrays()["w_max"].shape == ()
    with pytest.raises(ValueError, match="3 w_max values for 2 members"):
        compute_diagnostics(agent, params, batches, alpha, w_max=[1.0, 2.0, 3.0])
