"""Tests of the goal-conditioned member batch sampler (spec §6) on small synthetic compact datasets."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.data.sampler import MemberBatchSampler, validation_batches

KEYS = ("observations", "actions", "next_observations", "value_goals", "actor_goals", "rewards", "masks")


def make_dataset(lengths: list[int], act_dim: int = 2) -> GoalDataset:
    """Compact dataset of trajectories with ``lengths`` stored states each.

    Observation of global index ``n`` in trajectory ``t`` at time ``τ``: ``[t, τ, n]`` (float32, exact for small ``n``);
    actions ``[n, −n]``.
    """
    traj = np.concatenate([np.full(n, t) for t, n in enumerate(lengths)])
    time = np.concatenate([np.arange(n) for n in lengths])
    n_states = traj.shape[0]
    index = np.arange(n_states)
    observations = np.stack([traj, time, index], axis=1).astype(np.float32)
    actions = np.stack([index, -index][:act_dim], axis=1).astype(np.float32)
    last = np.cumsum(lengths) - 1
    terminals = np.zeros(n_states, np.float32)
    terminals[last] = 1.0
    terminals[last - 1] = 1.0
    valids = np.ones(n_states, np.float32)
    valids[last] = 0.0
    return GoalDataset(observations, actions, terminals, valids, source="synthetic")


def traj_of(ds: GoalDataset, idx: np.ndarray) -> np.ndarray:
    return ds.observations[idx, 0].astype(np.int64)


def within(observed: float, expected: float, n: int, sigmas: float = 5.0) -> bool:
    """``observed`` fraction of ``n`` Bernoulli draws is within ``sigmas`` binomial std of ``expected``."""
    std = np.sqrt(max(expected * (1.0 - expected), 1e-12) / n)
    return abs(observed - expected) <= sigmas * std + 1e-12


def draw(ds: GoalDataset, config: GoalSamplingConfig, n_batches: int = 4, batch: int = 25_000, members: int = 2):
    """Concatenated flat index arrays ``(i, j_v, j_π)`` over several draws of several members."""
    sampler = MemberBatchSampler(ds, config, list(range(members)))
    parts = [sampler.sample_indices(batch) for _ in range(n_batches)]
    return tuple(np.concatenate([p[k].ravel() for p in parts]) for k in range(3))


# ---------------------------------------------------------------- config


def test_config_defaults_and_json_round_trip() -> None:
    config = GoalSamplingConfig()
    assert (config.value_p_curgoal, config.value_p_trajgoal, config.value_p_randomgoal) == (0.2, 0.5, 0.3)
    assert config.value_geom_sample and not config.actor_geom_sample
    assert (config.actor_p_curgoal, config.actor_p_trajgoal, config.actor_p_randomgoal) == (0.0, 1.0, 0.0)
    assert config.discount == 0.99 and config.gc_negative
    other = GoalSamplingConfig(value_p_curgoal=0, value_p_trajgoal=1, value_p_randomgoal=0, discount=0.995)
    for c in (config, other):
        assert GoalSamplingConfig(**json.loads(json.dumps(dataclasses.asdict(c)))) == c
    assert isinstance(other.value_p_trajgoal, float)
    qrl = GoalSamplingConfig.for_agent("qrl")
    assert qrl.value_p_randomgoal == 1.0 and not qrl.gc_negative
    assert GoalSamplingConfig.for_agent("crl").value_p_trajgoal == 1.0
    assert GoalSamplingConfig.for_agent("GCIVL") == config


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(value_p_curgoal=-0.1, value_p_trajgoal=0.8), r"value_p_curgoal = -0\.1.*\[0, 1\]"),
        (dict(actor_p_trajgoal=1.5, actor_p_randomgoal=-0.5), r"actor_p_trajgoal = 1\.5.*\[0, 1\]"),
        (dict(value_p_randomgoal=0.4), r"value_p_curgoal \+ value_p_trajgoal \+ value_p_randomgoal.*sum to 1"),
        (dict(actor_p_curgoal=0.5), r"actor_p_curgoal \+ actor_p_trajgoal.*= 1\.5.*sum to 1"),
        (dict(discount=1.0), r"discount = 1\.0.*\(0, 1\)"),
        (dict(discount=0), r"discount = 0\.0.*\(0, 1\)"),
        (dict(value_geom_sample=1), r"value_geom_sample = 1.*bool"),
        (dict(value_p_curgoal="0.2"), r"value_p_curgoal = '0\.2'.*real number"),
    ],
)
def test_config_validation_names_field(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GoalSamplingConfig(**kwargs)


def test_config_nan_rejected() -> None:
    with pytest.raises(ValueError, match="value_p_trajgoal = nan"):
        GoalSamplingConfig(value_p_trajgoal=float("nan"))


# ---------------------------------------------------------------- shapes and the compact format


def test_sample_shapes_dtypes_and_consistency_with_indices() -> None:
    ds = make_dataset([5, 9, 3, 30])
    config = GoalSamplingConfig()
    batch = MemberBatchSampler(ds, config, [3, 4, 5]).sample(17)
    i, jv, ja = MemberBatchSampler(ds, config, [3, 4, 5]).sample_indices(17)
    assert set(batch) == set(KEYS)
    for key in ("observations", "next_observations", "value_goals", "actor_goals"):
        assert batch[key].shape == (3, 17, 3)
    assert batch["actions"].shape == (3, 17, 2)
    assert batch["rewards"].shape == batch["masks"].shape == (3, 17)
    assert all(t.dtype == torch.float32 and t.device.type == "cpu" for t in batch.values())
    assert i.shape == jv.shape == ja.shape == (3, 17) and i.dtype == np.int64
    obs, act = torch.from_numpy(ds.observations), torch.from_numpy(ds.actions)
    assert torch.equal(batch["observations"], obs[i])
    assert torch.equal(batch["next_observations"], obs[i + 1])
    assert torch.equal(batch["value_goals"], obs[jv])
    assert torch.equal(batch["actor_goals"], obs[ja])
    assert torch.equal(batch["actions"], act[i])


def test_hand_built_compact_terminals() -> None:
    # Two trajectories of 4 and 3 stored states, in OGBench's compact form.
    obs = np.arange(7, dtype=np.float32)[:, None]
    ds = GoalDataset(
        observations=obs,
        actions=np.zeros((7, 1), np.float32),
        terminals=np.array([0, 0, 1, 1, 0, 1, 1], np.float32),
        valids=np.array([1, 1, 1, 0, 1, 1, 0], np.float32),
    )
    assert ds.valid_indices.tolist() == [0, 1, 2, 4, 5]
    assert ds.trajectory_end.tolist() == [2, 2, 2, 3, 5, 5, 6]
    geom = GoalSamplingConfig(
        value_p_curgoal=0, value_p_trajgoal=1, value_p_randomgoal=0, discount=0.5, actor_p_trajgoal=1
    )
    i, jv, ja = draw(ds, geom, n_batches=1, batch=5000)
    assert set(i.tolist()) == {0, 1, 2, 4, 5}
    assert set(zip(i.tolist(), jv.tolist(), strict=True)) == {(0, 1), (0, 2), (1, 2), (2, 2), (4, 5), (5, 5)}
    # Non-geometric: from 0, round(u·1 + (1 − u)·2) ∈ {1, 2}; the last valid state of a trajectory is its own goal.
    assert set(zip(i.tolist(), ja.tolist(), strict=True)) == {(0, 1), (0, 2), (1, 2), (2, 2), (4, 5), (5, 5)}
    batch = MemberBatchSampler(ds, geom, [0]).sample(2000)
    s, s_next = batch["observations"][0, :, 0], batch["next_observations"][0, :, 0]
    assert torch.equal(s_next, s + 1)
    # (2, 2) and (5, 5) are successes: reward 0 and mask 0 there, −1 and 1 elsewhere.
    success = batch["value_goals"][0, :, 0] == s
    assert torch.equal(batch["masks"][0], (~success).float())
    assert torch.equal(batch["rewards"][0], success.float() - 1.0)
    assert torch.all(success == ((s == 2) | (s == 5)))


# ---------------------------------------------------------------- transition and goal semantics


def test_transitions_uniform_and_next_state_in_trajectory() -> None:
    ds = make_dataset([2, 7, 13, 4, 25])
    i, _, _ = draw(ds, GoalSamplingConfig())
    assert np.isin(i, ds.valid_indices).all()
    assert (traj_of(ds, i + 1) == traj_of(ds, i)).all()
    counts = np.bincount(i, minlength=ds.num_states)[ds.valid_indices]
    p = 1.0 / ds.num_transitions
    assert all(within(c / i.size, p, i.size) for c in counts)


def mixture_expectation(ds: GoalDataset, p_cur: float, p_traj: float, p_rand: float) -> tuple[float, float, float]:
    """Exact P(j = i), P(j in i's trajectory and j > i), P(other) (i and the random goal uniform over valid states)."""
    valid = ds.valid_indices
    f = ds.trajectory_end[valid]
    n = valid.size
    last = np.mean(f == valid)  # P(i = f(i)): the trajectory goal is i itself
    rand_cur = 1.0 / n
    rand_fwd = np.mean(f - valid) / n  # valid states after i in its trajectory, over all valid states
    cur = p_cur + p_traj * last + p_rand * rand_cur
    fwd = p_traj * (1.0 - last) + p_rand * rand_fwd
    return cur, fwd, 1.0 - cur - fwd


@pytest.mark.parametrize(("p_cur", "p_traj", "p_rand"), [(0.2, 0.5, 0.3), (0.1, 0.3, 0.6), (0.5, 0.0, 0.5)])
def test_goal_mixture_fractions(p_cur: float, p_traj: float, p_rand: float) -> None:
    ds = make_dataset([40, 60, 25, 80, 50, 33, 90, 47, 70, 55])
    config = GoalSamplingConfig(
        value_p_curgoal=p_cur,
        value_p_trajgoal=p_traj,
        value_p_randomgoal=p_rand,
        actor_p_curgoal=p_rand,
        actor_p_trajgoal=p_cur,
        actor_p_randomgoal=p_traj,
        actor_geom_sample=True,
    )
    i, jv, ja = draw(ds, config)
    for j, probs in ((jv, (p_cur, p_traj, p_rand)), (ja, (p_rand, p_cur, p_traj))):
        cur, fwd, other = mixture_expectation(ds, *probs)
        is_cur = j == i
        is_fwd = (traj_of(ds, j) == traj_of(ds, i)) & (j > i)
        for observed, expected in ((is_cur.mean(), cur), (is_fwd.mean(), fwd), ((~is_cur & ~is_fwd).mean(), other)):
            assert within(observed, expected, i.size), (observed, expected)
    # Value and actor goals are drawn independently (given i; away from trajectory ends P(j = i | i) is constant).
    inner = ds.trajectory_end[i] > i
    cur_v, cur_a = jv[inner] == i[inner], ja[inner] == i[inner]
    assert within((cur_v & cur_a).mean(), cur_v.mean() * cur_a.mean(), int(inner.sum()))


def test_geometric_offsets_mean_and_truncation() -> None:
    gamma = 0.99
    ds = make_dataset([20_000, 15_000, 300])
    config = GoalSamplingConfig(value_p_curgoal=0, value_p_trajgoal=1, value_p_randomgoal=0, discount=gamma)
    i, jv, _ = draw(ds, config)
    f = ds.trajectory_end[i]
    assert (jv > i).sum() == (f > i).sum() and (jv[f == i] == i[f == i]).all()
    assert (jv <= f).all() and (traj_of(ds, jv) == traj_of(ds, i)).all()
    assert ds.valids[jv].all()
    k = (jv - i)[f - i > 5000]  # truncation probability γ^5000 ≈ 1e-22
    n = k.size
    mean, std = 1.0 / (1.0 - gamma), np.sqrt(gamma) / (1.0 - gamma)
    assert abs(k.mean() - mean) < 5 * std / np.sqrt(n), k.mean()
    assert k.min() == 1 and within((k == 1).mean(), 1.0 - gamma, n)
    assert within((k > 100).mean(), gamma**100, n)
    # Truncated: for f(i) − i = d ≥ 1 the goal is f(i) with probability P(k ≥ d) = γ^(d − 1).
    d = f - i
    for dist in (1, 5, 50, 200):
        sel = d == dist
        assert within((jv[sel] == f[sel]).mean(), gamma ** (dist - 1), int(sel.sum()))


def test_uniform_trajectory_goals_support_and_half_weight_endpoints() -> None:
    ds = make_dataset([12, 3, 6])
    config = GoalSamplingConfig(actor_p_curgoal=0, actor_p_trajgoal=1, actor_p_randomgoal=0, actor_geom_sample=False)
    i, _, ja = draw(ds, config)
    f = ds.trajectory_end[i]
    for start in ds.valid_indices:
        goals = ja[i == start]
        end = int(ds.trajectory_end[start])
        if start == end:
            assert (goals == start).all()
            continue
        support = np.arange(start + 1, end + 1)
        assert set(goals.tolist()) == set(support.tolist())
        # round(x) for x ~ U[i + 1, f(i)]: interior integers weight 1/(d − 1), both endpoints 1/(2(d − 1)).
        d = end - start
        if d == 1:
            continue
        expected = np.full(d, 1.0 / (d - 1))
        expected[[0, -1]] /= 2.0
        observed = np.bincount(goals - start - 1, minlength=d) / goals.size
        assert all(within(o, e, goals.size) for o, e in zip(observed, expected, strict=True)), (
            start,
            observed,
            expected,
        )
    assert (ja <= f).all() and ds.valids[ja].all()


def test_random_goals_uniform_over_valid_states() -> None:
    ds = make_dataset([5, 9, 3, 11])
    config = GoalSamplingConfig.for_agent("qrl")
    i, jv, ja = draw(ds, config)
    assert np.isin(jv, ds.valid_indices).all()
    counts = np.bincount(jv, minlength=ds.num_states)
    assert (counts[ds.valids < 0.5] == 0).all()
    p = 1.0 / ds.num_transitions
    assert all(within(c / jv.size, p, jv.size) for c in counts[ds.valid_indices])
    # The random goal is independent of i: it lands on i at rate 1/N_valid.
    assert within((jv == i).mean(), p, jv.size)


def test_current_goal_only() -> None:
    ds = make_dataset([5, 9, 3])
    config = GoalSamplingConfig(
        value_p_curgoal=1.0, value_p_trajgoal=0, value_p_randomgoal=0, actor_p_curgoal=1.0, actor_p_trajgoal=0
    )
    sampler = MemberBatchSampler(ds, config, [0, 1])
    i, jv, ja = sampler.sample_indices(500)
    assert (jv == i).all() and (ja == i).all()
    batch = sampler.sample(500)
    assert torch.all(batch["rewards"] == 0) and torch.all(batch["masks"] == 0)
    assert torch.equal(batch["value_goals"], batch["observations"])


@pytest.mark.parametrize("gc_negative", [True, False])
def test_rewards_and_masks(gc_negative: bool) -> None:
    ds = make_dataset([5, 9, 3, 11])
    config = GoalSamplingConfig(gc_negative=gc_negative)
    i, jv, _ = MemberBatchSampler(ds, config, [0, 1]).sample_indices(3000)
    batch = MemberBatchSampler(ds, config, [0, 1]).sample(3000)
    success = torch.from_numpy(jv == i).float()
    assert 0.2 < success.mean() < 0.5
    assert torch.equal(batch["masks"], 1.0 - success)
    assert torch.equal(batch["rewards"], success - 1.0 if gc_negative else success)


# ---------------------------------------------------------------- streams, members, state


def test_determinism_and_member_independence() -> None:
    ds = make_dataset([40, 7, 90, 13])
    config = GoalSamplingConfig()
    alone = MemberBatchSampler(ds, config, [7])
    alone_again = MemberBatchSampler(ds, config, [7])
    many_seeds = [s for s in range(100, 163)]
    many_seeds.insert(37, 7)
    many = MemberBatchSampler(ds, config, many_seeds)
    differs = False
    for _ in range(4):
        a, b, c = alone.sample(64), alone_again.sample(64), many.sample(64)
        for key in KEYS:
            assert torch.equal(a[key], b[key])
            assert torch.equal(a[key][0], c[key][37])
        differs |= not torch.equal(c["observations"][36], c["observations"][37])
    assert differs


def test_same_seed_different_config_shares_transitions() -> None:
    ds = make_dataset([40, 7, 90, 13])
    i1, _, _ = MemberBatchSampler(ds, GoalSamplingConfig(), [3]).sample_indices(256)
    i2, _, _ = MemberBatchSampler(ds, GoalSamplingConfig.for_agent("qrl"), [3]).sample_indices(256)
    assert np.array_equal(i1, i2)


def test_member_subset_sampling() -> None:
    ds = make_dataset([40, 7, 90, 13])
    config = GoalSamplingConfig()
    full = MemberBatchSampler(ds, config, [1, 2, 3])
    partial = MemberBatchSampler(ds, config, [1, 2, 3])
    first = full.sample(32)
    sub = partial.sample(32, members=[2, 0])
    assert sub["observations"].shape == (2, 32, 3)
    assert torch.equal(sub["value_goals"][0], first["value_goals"][2])
    assert torch.equal(sub["value_goals"][1], first["value_goals"][0])
    # Member 1 did not advance in `partial`: its next draw is full's first draw.
    again = partial.sample(32, members=[1])
    assert torch.equal(again["actor_goals"][0], first["actor_goals"][1])
    with pytest.raises(ValueError, match="member position 3"):
        partial.sample(8, members=[3])
    with pytest.raises(ValueError, match="members is empty"):
        partial.sample(8, members=[])
    with pytest.raises(ValueError, match="at most once"):
        partial.sample(8, members=[0, 0])


def test_state_round_trip_through_json() -> None:
    ds = make_dataset([40, 7, 90, 13])
    config = GoalSamplingConfig()
    sampler = MemberBatchSampler(ds, config, [11, 12, 13])
    sampler.sample(50)
    state = json.loads(json.dumps(sampler.get_state()))
    expected = [sampler.sample(50) for _ in range(3)]
    restored = MemberBatchSampler(ds, config, [11, 12, 13])
    restored.set_state(state)
    for want in expected:
        got = restored.sample(50)
        assert all(torch.equal(got[k], want[k]) for k in KEYS)
    with pytest.raises(ValueError, match="member seed 11"):
        MemberBatchSampler(ds, config, [99, 12, 13]).set_state(state)
    with pytest.raises(ValueError, match="3 sampler states for 2 members"):
        MemberBatchSampler(ds, config, [11, 12]).set_state(state)


def test_validation_batches_fixed() -> None:
    val = make_dataset([30, 12, 45])
    config = GoalSamplingConfig()
    first = validation_batches(val, config, batch_size=64, num_batches=5)
    assert first["observations"].shape == (5, 64, 3) and first["rewards"].shape == (5, 64)
    np.random.seed(123)
    torch.manual_seed(123)
    MemberBatchSampler(val, config, [0, 1]).sample(64)  # unrelated draws change nothing
    second = validation_batches(val, config, batch_size=64, num_batches=5)
    assert all(torch.equal(first[k], second[k]) for k in KEYS)
    other_seed = validation_batches(val, config, batch_size=64, num_batches=5, seed=1)
    assert not torch.equal(first["observations"], other_seed["observations"])
    # Batches differ from one another (the generator advances between them).
    assert not torch.equal(first["observations"][0], first["observations"][1])


def test_bad_arguments() -> None:
    ds = make_dataset([5, 6])
    with pytest.raises(ValueError, match="member seed -1"):
        MemberBatchSampler(ds, GoalSamplingConfig(), [-1])
    with pytest.raises(ValueError, match="member_seeds is empty"):
        MemberBatchSampler(ds, GoalSamplingConfig(), [])
    with pytest.raises(ValueError, match="batch_size = 0"):
        MemberBatchSampler(ds, GoalSamplingConfig(), [0]).sample(0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_batches_match_cpu() -> None:
    ds = make_dataset([40, 7, 90, 13])
    config = GoalSamplingConfig()
    cpu = MemberBatchSampler(ds, config, [0, 1, 2]).sample(128)
    gpu = MemberBatchSampler(ds, config, [0, 1, 2], device="cuda").sample(128)
    for key in KEYS:
        assert gpu[key].device.type == "cuda"
        assert torch.equal(gpu[key].cpu(), cpu[key])


# ---------------------------------------------------------------- per-member configs (Member.hyper)


def test_member_configs_give_each_member_the_batches_of_its_own_sampler() -> None:
    ds = make_dataset([40, 7, 90, 13, 300])
    shared = GoalSamplingConfig()
    configs = [
        GoalSamplingConfig(),
        GoalSamplingConfig(value_p_curgoal=1.0, value_p_trajgoal=0.0, value_p_randomgoal=0.0, discount=0.9),
        GoalSamplingConfig(value_p_curgoal=0.0, value_p_trajgoal=1.0, value_p_randomgoal=0.0, discount=0.5),
        GoalSamplingConfig(value_p_curgoal=0.0, value_p_trajgoal=0.0, value_p_randomgoal=1.0),
        GoalSamplingConfig(
            value_p_curgoal=0.3,
            value_p_trajgoal=0.3,
            value_p_randomgoal=0.4,
            discount=0.999,
            actor_p_curgoal=0.2,
            actor_p_trajgoal=0.5,
            actor_p_randomgoal=0.3,
        ),
    ]
    seeds = [5, 6, 7, 8, 9]
    batched = MemberBatchSampler(ds, shared, seeds, member_configs=configs)
    alone = [MemberBatchSampler(ds, c, [s]) for c, s in zip(configs, seeds, strict=True)]
    for _ in range(3):
        together = batched.sample(128)
        for m, sampler in enumerate(alone):
            own = sampler.sample(128)
            for key in KEYS:
                assert torch.equal(together[key][m], own[key][0]), (m, key)
    # p_cur = 1: every value goal is the current state; p_traj = 1 with γ = 0.5: mostly one step ahead.
    i, jv, _ = MemberBatchSampler(ds, shared, seeds, member_configs=configs).sample_indices(4096)
    assert (jv[1] == i[1]).all() and (jv[2] > i[2]).mean() > 0.9 and np.median(jv[2] - i[2]) <= 2
    # A subset draws each member's own batch too (positions index the per-member configs).
    sub = batched.sample(64, members=[4, 1])
    assert torch.equal(sub["value_goals"][0], alone[4].sample(64)["value_goals"][0])
    assert torch.equal(sub["value_goals"][1], alone[1].sample(64)["value_goals"][0])


def test_per_member_discount_geometric_offsets_by_hand() -> None:
    """j_v = min(i + ⌊log(1 − u) / log γ_m⌋ + 1, f(i)) from member m's own uniforms (row 0 the index, row 3 the
    offset), recomputed here from the documented generator; and the offsets' mean is 1 / (1 − γ_m)."""
    ds = make_dataset([20_000, 15_000])
    gammas = [0.9, 0.995]
    configs = [
        GoalSamplingConfig(value_p_curgoal=0, value_p_trajgoal=1, value_p_randomgoal=0, discount=g) for g in gammas
    ]
    seeds = [3, 4]
    sampler = MemberBatchSampler(ds, configs[0], seeds, member_configs=configs)
    batch = 20_000
    i, jv, _ = sampler.sample_indices(batch)
    valid = np.flatnonzero(ds.valids)
    for m, (seed, gamma) in enumerate(zip(seeds, gammas, strict=True)):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0x5A3D_0001,))))
        u = rng.random((9, batch))
        i_hand = valid[np.floor(u[0] * valid.size).astype(np.int64)]
        k = np.floor(np.log(1.0 - u[3]) / np.log(gamma)).astype(np.int64) + 1
        assert np.array_equal(i[m], i_hand)
        assert np.array_equal(jv[m], np.minimum(i_hand + k, ds.trajectory_end[i_hand]))
        far = ds.trajectory_end[i[m]] - i[m] > 5000
        offsets = (jv[m] - i[m])[far]
        std = np.sqrt(gamma) / (1.0 - gamma)
        assert abs(offsets.mean() - 1.0 / (1.0 - gamma)) < 5 * std / np.sqrt(offsets.size), (gamma, offsets.mean())


def test_member_configs_validation() -> None:
    ds = make_dataset([40, 7])
    config = GoalSamplingConfig()
    with pytest.raises(ValueError, match="2 member sampling configs for 3 member seeds"):
        MemberBatchSampler(ds, config, [0, 1, 2], member_configs=[config, config])
    other = dataclasses.replace(config, value_geom_sample=False)
    with pytest.raises(ValueError, match="value_geom_sample"):
        MemberBatchSampler(ds, config, [0, 1], member_configs=[config, other])
    with pytest.raises(ValueError, match="gc_negative"):
        MemberBatchSampler(ds, config, [0], member_configs=[dataclasses.replace(config, gc_negative=False)])
    assert MemberBatchSampler(ds, config, [0]).member_configs is None


@pytest.mark.parametrize("p_random", [0.0, 0.5, 1.0])
def test_hierarchical_goals_are_ogbench_s_and_leave_the_streams_unchanged(p_random: float) -> None:
    ds = make_dataset([30, 7, 50])
    k = 5
    config = GoalSamplingConfig(actor_p_curgoal=0.0, actor_p_trajgoal=1 - p_random, actor_p_randomgoal=p_random)
    flat = MemberBatchSampler(ds, config, [3, 8]).sample(4000)
    batch = MemberBatchSampler(ds, config, [3, 8], subgoal_steps=k).sample(4000)
    for key in KEYS:  # the same draws: hierarchical goals take no uniform of their own
        assert torch.equal(batch[key], flat[key]), key
    index = lambda key: batch[key][..., 2].numpy().astype(np.int64)  # noqa: E731 (observation n is [t, τ, n])
    i, j_actor = index("observations"), index("actor_goals")
    last_valid = np.array([28, 35, 85])[traj_of(ds, i)]  # f(i): each trajectory's last stored state is invalid
    assert np.array_equal(index("low_actor_goals"), np.minimum(i + k, last_valid))
    target = index("high_actor_targets")
    from_trajectory = np.minimum(i + k, j_actor)
    from_random = np.minimum(i + k, last_valid)
    assert np.all((target == from_trajectory) | (target == from_random))
    in_future = (traj_of(ds, j_actor) == traj_of(ds, i)) & (j_actor > i)
    if p_random == 0.0:  # uniform trajectory goals only: every target is min(i + k, j_π)
        assert in_future[i < last_valid].all() and np.array_equal(target, from_trajectory)
    if p_random == 1.0:
        assert np.array_equal(target, from_random)
    if p_random == 0.5:  # a goal outside i's future is a random one; both branches occur where they differ
        assert np.array_equal(target[~in_future], from_random[~in_future])
        assert (~in_future).mean() == pytest.approx(0.5 * (1 - 50 / 84 * 0.5), abs=0.1)
        differ = from_trajectory != from_random
        assert (target[differ & in_future] == from_trajectory[differ & in_future]).mean() > 0.8


def test_hierarchical_goals_refuse_a_current_state_actor_goal_and_bad_steps() -> None:
    ds = make_dataset([30, 7])
    with pytest.raises(ValueError, match="actor_p_curgoal = 0.2 with hierarchical goals"):
        MemberBatchSampler(ds, GoalSamplingConfig(actor_p_curgoal=0.2, actor_p_trajgoal=0.8), [0], subgoal_steps=25)
    with pytest.raises(ValueError, match="subgoal_steps = 0"):
        MemberBatchSampler(ds, GoalSamplingConfig(), [0], subgoal_steps=0)
