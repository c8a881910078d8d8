"""Mixed precision: bfloat16 hidden layers with float32 heads, losses and optimiser; TF32 on CUDA only.

Tolerances, and why: bfloat16 keeps 8 significant bits, so every hidden activation carries a relative rounding error
of up to 2⁻⁹ ≈ 0.2 %. A member trained in bfloat16 therefore differs from the same member in float32 by far more
than float rounding (here: the size of a fraction of its own Adam steps). What bfloat16 must *not* change is member
independence: a member's training may not depend on what it is batched with. Batching can still change which
kernel blocks a matrix product (a different accumulation order, which bfloat16 rounding can expose), so the test
allows a difference, but one at most 1 % of the float32-vs-bfloat16 difference of the same member — the size of
change bfloat16 itself brings.
"""

from __future__ import annotations

import warnings

import pytest
import torch

from gcrl_hpo.agents import precision as precision_module
from gcrl_hpo.agents.config import PrecisionError, check_precision
from gcrl_hpo.agents.gcivl import VALUE
from gcrl_hpo.agents.precision import PrecisionWarning, bfloat16_hardware, compute_dtype, matmul_precision
from gcrl_hpo.agents.registry import agent_class, make_agent
from gcrl_hpo.data.sampler import MemberBatchSampler
from gcrl_hpo.training.train import Member, MemberTrainer

AGENT_NAMES = ("gciql", "gcivl", "qrl", "crl")


def small(name: str, dataset, width: int = 32, batch: int = 32):
    config = (
        agent_class(name)
        .default_config()
        .replace(actor_hidden=(width, width), value_hidden=(width, width), batch_size=batch, latent_dim=16)
    )
    return make_agent(name, config, dataset.obs_dim, dataset.action_dim)


def test_precision_names_are_checked_with_the_allowed_values_in_the_message():
    assert check_precision("bf16") == "bfloat16" and check_precision("FP32") == "float32"
    assert check_precision("tf32") == "tf32"
    assert compute_dtype("bfloat16") is torch.bfloat16 and compute_dtype("tf32") is None
    with pytest.raises(PrecisionError, match="'float16' is unknown: choose one of float32, bfloat16, tf32"):
        check_precision("float16")


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_bfloat16_keeps_heads_losses_and_gradients_in_float32(name, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = small(name, dataset)
    low = agent.with_precision("bfloat16")
    assert agent.compute_dtype is None and low.compute_dtype is torch.bfloat16 and low.layout is agent.layout
    params = agent.layout.init([0, 1], "cpu").requires_grad_(True)
    target = params[:, agent.layout.group_slice(agent.target_group)].detach() if agent.target_group else None
    batch = MemberBatchSampler(dataset, agent.config.sampling, [0, 1]).sample(agent.config.batch_size)
    views = agent.layout.unpack(params)
    target_views = agent.target_layout.unpack(target) if target is not None else None
    temperature = torch.tensor([3.0, 10.0])
    loss, info = low.losses(views, target_views, batch, temperature)
    assert loss.dtype == torch.float32 and all(v.dtype == torch.float32 for v in info.values())
    (grad,) = torch.autograd.grad(loss.sum(), params)
    assert grad.dtype == torch.float32 and torch.isfinite(grad).all()
    args = (batch["observations"], batch["actions"], batch["next_observations"], batch["actor_goals"])
    assert low.advantage(views, *args).dtype == torch.float32
    assert low.goal_score(views, batch["observations"], batch["actor_goals"]).dtype == torch.float32
    assert low.actor_mean(views, batch["observations"], batch["actor_goals"]).dtype == torch.float32
    # It really computes in bfloat16: close to float32, not equal.
    reference, reference_info = agent.losses(views, target_views, batch, temperature)
    assert not torch.equal(loss, reference)
    for key in ("value/loss", "critic/loss"):  # no exponential in between: bfloat16's own ~0.2 % per activation
        if key in info:
            torch.testing.assert_close(info[key], reference_info[key], rtol=0.02, atol=1e-3)
    # The actor loss weighs by exp(α·A) with α up to 10, which multiplies the advantages' rounding error.
    torch.testing.assert_close(info["actor/loss"], reference_info["actor/loss"], rtol=0.1, atol=0.05)


def test_float32_value_heads_are_what_keep_the_advantage_from_drowning_in_rounding(goal_dataset_factory):
    """Values near −80 (a value function of γ = 0.99 and rewards −1) with one-step advantages of ~0.2: rounding V to
    bfloat16 (naive autocast: output layer in bfloat16 too) moves it in steps of 0.5, which buries the advantage; our
    bfloat16 keeps the head in float32 and the advantage keeps its float32 value to a few percent of its spread."""
    dataset = goal_dataset_factory()
    agent = small("gcivl", dataset, width=64, batch=256)
    params = agent.layout.init([0, 1], "cpu")
    views = agent.layout.unpack(params)
    views[f"{VALUE}/2/b"].fill_(-80.0)
    batch = MemberBatchSampler(dataset, agent.config.sampling, [0, 1]).sample(256)
    args = (batch["observations"], batch["actions"], batch["next_observations"], batch["actor_goals"])
    exact = agent.advantage(views, *args)
    ours = agent.with_precision("bfloat16").advantage(views, *args)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        naive = agent.advantage(views, *args).float()
    spread = exact.std()
    ours_error = (ours - exact).abs().mean() / spread
    naive_error = (naive - exact).abs().mean() / spread
    assert ours_error < 0.05, ours_error  # measured 0.02
    assert naive_error > 0.5, naive_error  # measured 0.82: the mean error is most of the spread


def test_the_input_layer_sees_the_observations_in_float32():
    """Positions of tens of units: bfloat16's spacing there (0.125 between 16 and 32) is larger than one step of the
    agent, so a network that cast its inputs to bfloat16 could not tell s from s' — and V(s') − V(s) is the GCIVL
    advantage. The input layer computes in float32 (bit for bit); the layers after it take its LayerNorm output,
    of order one, in bfloat16."""
    from gcrl_hpo.agents.nn import mlp, mlp_specs
    from gcrl_hpo.agents.params import ParamLayout

    layout = ParamLayout(mlp_specs("value/v", 2, (64, 64, 1), layer_norm=True))
    views = layout.unpack(layout.init([0], "cpu"))
    here = torch.tensor([[[20.01, 17.02]]])
    step = here + torch.tensor([[[0.03, -0.02]]])  # the same point in bfloat16
    assert torch.equal(here.to(torch.bfloat16), step.to(torch.bfloat16))

    def features(x, **kw):  # the input layer alone (GELU and LayerNorm included)
        return mlp(views, "value/v", x, 1, True, activate_final=True, **kw)

    ours = features(step, dtype=torch.bfloat16) - features(here, dtype=torch.bfloat16)
    assert torch.equal(ours, features(step) - features(here)) and ours.abs().max() > 1e-3
    with torch.autocast("cpu", dtype=torch.bfloat16):
        naive = features(step) - features(here)
    assert naive.abs().max() == 0  # the step is gone before the first product
    low = mlp(views, "value/v", step, 3, True, dtype=torch.bfloat16)
    assert low.dtype == torch.float32 and not torch.equal(low, mlp(views, "value/v", step, 3, True))


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_bfloat16_members_train_the_same_alone_and_inside_a_batch(name, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = small(name, dataset)
    member = Member(init_seed=7, data_seed=11, learning_rate=1e-3, awr_temperature=5.0)
    others = [Member(i, 100 + i, lr, alpha) for i, (lr, alpha) in enumerate([(1e-2, 0.0), (3e-5, 30.0), (3e-4, 1.0)])]
    alone = MemberTrainer(agent, dataset, [member], precision="bfloat16")
    batched = MemberTrainer(agent, dataset, [others[0], member, *others[1:]], precision="bfloat16")
    in_float32 = MemberTrainer(agent, dataset, [member])
    for trainer in (alone, batched, in_float32):
        trainer.train(10)
    bf16_effect = (alone.state.params[0] - in_float32.state.params[0]).abs().max()
    batching_effect = (batched.state.params[1] - alone.state.params[0]).abs().max()
    assert bf16_effect > 1e-4  # bfloat16 really changes the member
    assert batching_effect <= 0.01 * bf16_effect, (batching_effect, bf16_effect)
    assert not torch.allclose(batched.state.params[0], batched.state.params[1])


def test_bfloat16_overflow_freezes_only_that_member(goal_dataset_factory):
    """A hidden weight of 1e37 overflows the bfloat16 activations (max ≈ 3.4e38): that member's loss turns
    non-finite and it is frozen at step 0; its batchmate trains exactly as it does beside a healthy member."""
    dataset = goal_dataset_factory()
    agent = small("gcivl", dataset)
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 1, 1e-3, 3.0)]
    healthy = MemberTrainer(agent, dataset, members, precision="bfloat16")
    broken = MemberTrainer(agent, dataset, members, precision="bfloat16")
    weight = agent.layout.unpack(broken.state.params)[f"{VALUE}/1/w"]
    weight[1].fill_(1e37)
    frozen = broken.state.params[1].clone()
    healthy.train(5)
    broken.train(5)
    assert broken.state.diverged_at.tolist() == [-1, 0] and broken.state.steps.tolist() == [5, 0]
    torch.testing.assert_close(broken.state.params[1], frozen, rtol=0, atol=0)
    torch.testing.assert_close(broken.state.params[0], healthy.state.params[0], rtol=0, atol=0)
    assert healthy.state.diverged_at.tolist() == [-1, -1]


@pytest.mark.parametrize("fast_path", [None, "amx_bf16", "avx512_bf16"])
def test_bfloat16_warns_once_where_the_cpu_has_no_bfloat16_matrix_path(fast_path, monkeypatch, goal_dataset_factory):
    # The CPU's capability flags are the one input here that a test cannot vary on real hardware: they are replaced,
    # everything else (the trainer, the warning) is real.
    flags = {**torch.cpu.get_capabilities(), "amx_bf16": False, "avx512_bf16": False}
    if fast_path:
        flags[fast_path] = True
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: flags)
    precision_module._warn_slow_bfloat16.cache_clear()
    dataset = goal_dataset_factory()
    agent = small("gcivl", dataset)
    assert bfloat16_hardware("cpu") is (fast_path is not None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 3.0)], precision="float32")
        MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 3.0)], precision="bfloat16")
        MemberTrainer(agent, dataset, [Member(1, 1, 1e-3, 3.0)], precision="bf16")  # once per process
    slow = [w for w in caught if issubclass(w.category, PrecisionWarning)]
    if fast_path:
        assert slow == []
    else:
        assert len(slow) == 1
        message = str(slow[0].message)
        assert "no bfloat16 matrix path" in message and 'precision = "float32"' in message
        assert flags.get("cpu_name", "this CPU") in message
    precision_module._warn_slow_bfloat16.cache_clear()


def test_tf32_is_float32_off_cuda(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = small("qrl", dataset)
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 2, 3e-4, 10.0)]
    tf32 = MemberTrainer(agent, dataset, members, precision="tf32")
    fp32 = MemberTrainer(agent, dataset, members)
    tf32.train(4)
    fp32.train(4)
    assert tf32.compute_agent is not agent and tf32.compute_agent.compute_dtype is None
    torch.testing.assert_close(tf32.state.params, fp32.state.params, rtol=0, atol=0)
    before = torch.backends.cuda.matmul.allow_tf32
    with matmul_precision("tf32", "cpu"):
        assert torch.backends.cuda.matmul.allow_tf32 == before


def test_checkpoints_record_the_precision_and_restore_it(goal_dataset_factory, tmp_path):
    from gcrl_hpo.training.checkpoint import load_member_checkpoint, restore_trainer, save_member_checkpoint

    dataset = goal_dataset_factory()
    agent = small("gcivl", dataset)
    trainer = MemberTrainer(agent, dataset, [Member(0, 0, 1e-3, 3.0)], precision="bfloat16")
    trainer.train(2)
    save_member_checkpoint(trainer, 0, tmp_path / "m.safetensors")
    checkpoint = load_member_checkpoint(tmp_path / "m.safetensors", agent="gcivl")
    assert checkpoint.metadata["precision"] == "bfloat16"
    assert restore_trainer(agent, dataset, [checkpoint]).precision == "bfloat16"
    assert restore_trainer(agent, dataset, [checkpoint], precision="float32").precision == "float32"


@pytest.mark.slow
def test_compiled_bfloat16_step_matches_the_eager_one(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = small("gciql", dataset, width=16)
    members = [Member(0, 0, 1e-3, 3.0), Member(1, 1, 1e-2, 20.0)]
    eager = MemberTrainer(agent, dataset, members, precision="bfloat16")
    compiled = MemberTrainer(agent, dataset, members, precision="bfloat16", compile=True)
    float32 = MemberTrainer(agent, dataset, members)
    first = [trainer.step() for trainer in (eager, compiled, float32)]
    torch.testing.assert_close(first[1]["loss"], first[0]["loss"], rtol=0.02, atol=1e-3)
    for trainer in (eager, compiled, float32):
        trainer.train(3)
    # Inductor fuses the element-wise work and rounds to bfloat16 at other places than eager. Adam turns a flipped
    # sign of a near-zero gradient into a whole step (η), so a few parameters differ by up to η per step; the rest
    # agree to bfloat16's resolution, and on average compiled stays closer to eager than float32 is.
    eager_gap = (compiled.state.params - eager.state.params).abs()
    assert eager_gap.mean() < (float32.state.params - eager.state.params).abs().mean()
    assert (eager_gap > 1e-3).float().mean() < 0.01
    assert compiled.state.steps.tolist() == [4, 4]


def test_gciql_reads_its_advantages_from_its_bfloat16_critic_passes(goal_dataset_factory):
    """The bfloat16 GCIQL runs its critic Q in bfloat16 like V (module docstring of gciql, "Precision"): the AWR
    advantage is min(Q₁, Q₂)(s, g_π, a) − V(s, g_π) of the bfloat16 networks, float32 numbers (float32 heads) that
    differ from float32's advantage by rounding only."""
    from gcrl_hpo.agents.awr import ADVANTAGES_KEY

    dataset = goal_dataset_factory()
    agent = small("gciql", dataset)
    low = agent.with_precision("bfloat16")
    params = agent.layout.init([0, 1], "cpu")
    target = params[:, agent.layout.group_slice(agent.target_group)]
    batch = MemberBatchSampler(dataset, agent.config.sampling, [0, 1]).sample(agent.config.batch_size)
    views = agent.layout.unpack(params)
    args = (views, agent.target_layout.unpack(target), batch, torch.tensor([3.0, 1.0]))
    _, exact = agent.losses(*args)
    _, mixed = low.losses(*args)
    obs, goals, actions = batch["observations"], batch["actor_goals"], batch["actions"]
    q = low.critic(views, obs, goals, actions)
    assert q.dtype == torch.float32 and not torch.equal(q, agent.critic(views, obs, goals, actions))
    expected = q.min(dim=1).values - low.value(views, obs, goals)
    assert torch.equal(mixed[ADVANTAGES_KEY], expected)
    gap = (mixed[ADVANTAGES_KEY] - exact[ADVANTAGES_KEY]).abs()
    assert 0 < gap.max() < 0.05 * exact[ADVANTAGES_KEY].abs().max()
