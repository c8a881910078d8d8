"""Member checkpoints: exact continuation, checksum and identity checks, no pickle."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.training.checkpoint import (
    CheckpointError,
    load_member_checkpoint,
    member_checkpoint_bytes,
    read_member_checkpoint,
    restore_trainer,
    save_member_checkpoint,
)
from gcrl_hpo.training.snapshot import (
    SnapshotError,
    read_snapshot,
    resume_from_snapshots,
    snapshot_bytes,
    snapshot_state,
)
from gcrl_hpo.training.train import Member, MemberTrainer

TINY = GCIVL.default_config().replace(actor_hidden=(16, 16), value_hidden=(16, 16), batch_size=32)
MEMBERS = [Member(0, 10, 1e-3, 3.0), Member(1, 11, 3e-4, 20.0)]


def make(dataset, config=TINY):
    return make_agent("gcivl", config, dataset.obs_dim, dataset.action_dim)


def test_k_steps_save_load_k_more_equals_2k_straight(tmp_path, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make(dataset)
    straight = MemberTrainer(agent, dataset, MEMBERS)
    straight.train(8)

    first = MemberTrainer(agent, dataset, MEMBERS)
    first.train(4)
    paths = [tmp_path / f"member-{m}.safetensors" for m in range(len(MEMBERS))]
    digests = [save_member_checkpoint(first, m, path, extra={"phase": 1}) for m, path in enumerate(paths)]
    assert all(len(d) == 64 for d in digests)
    del first

    checkpoints = [load_member_checkpoint(p, agent="gcivl", obs_dim=dataset.obs_dim) for p in paths]
    assert checkpoints[1].member == MEMBERS[1] and checkpoints[1].step == 4
    assert checkpoints[0].metadata["extra"] == {"phase": 1}
    resumed = restore_trainer(agent, dataset, checkpoints)
    resumed.train(4)
    assert torch.equal(resumed.state.params, straight.state.params)
    assert torch.equal(resumed.state.target, straight.state.target)
    assert torch.equal(resumed.state.adam.exp_avg_sq, straight.state.adam.exp_avg_sq)
    assert resumed.state.steps.tolist() == [8, 8]


def test_tampered_file_fails_the_checksum(tmp_path, goal_dataset_factory):
    dataset = goal_dataset_factory()
    trainer = MemberTrainer(make(dataset), dataset, MEMBERS[:1])
    path = tmp_path / "m.safetensors"
    save_member_checkpoint(trainer, 0, path)
    data = bytearray(path.read_bytes())
    data[-5] ^= 0xFF  # flip bits in the last tensor's bytes
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="sha256"):
        load_member_checkpoint(path)


def test_garbage_and_pickle_files_are_refused(tmp_path):
    path = tmp_path / "evil.safetensors"
    path.write_bytes(b"\x80\x04\x95" + b"not a safetensors file" * 10)  # a pickle header is never unpickled
    with pytest.raises(CheckpointError, match="not a readable"):
        load_member_checkpoint(path)
    with pytest.raises(CheckpointError, match="not found"):
        load_member_checkpoint(tmp_path / "missing.safetensors")


def test_mismatched_agent_or_dimensions_are_refused(tmp_path, goal_dataset_factory):
    dataset = goal_dataset_factory()
    trainer = MemberTrainer(make(dataset), dataset, MEMBERS[:1])
    path = tmp_path / "m.safetensors"
    save_member_checkpoint(trainer, 0, path)
    with pytest.raises(CheckpointError, match="agent"):
        load_member_checkpoint(path, agent="qrl")
    with pytest.raises(CheckpointError, match="obs_dim"):
        load_member_checkpoint(path, obs_dim=dataset.obs_dim + 1)
    bigger = make(dataset, TINY.replace(value_hidden=(32, 32)))
    with pytest.raises(CheckpointError, match="parameters"):
        restore_trainer(bigger, dataset, [load_member_checkpoint(path)])


def test_metadata_is_plain_json(tmp_path, goal_dataset_factory):
    dataset = goal_dataset_factory()
    trainer = MemberTrainer(make(dataset), dataset, MEMBERS[:1])
    path = tmp_path / "m.safetensors"
    save_member_checkpoint(trainer, 0, path)
    header_size = int.from_bytes(path.read_bytes()[:8], "little")
    header = json.loads(path.read_bytes()[8 : 8 + header_size])
    metadata = json.loads(header["__metadata__"]["gcrl_hpo"])
    assert metadata["agent"] == "gcivl" and metadata["agent_config"]["value_hidden"] == [16, 16]
    assert set(header) - {"__metadata__"} == {"params", "target", "adam/exp_avg", "adam/exp_avg_sq", "counters"}


# ---------------------------------------------------------------------------------------------------------------------
# Training snapshots

SNAPSHOT_MEMBERS = [*MEMBERS, Member(2, 12, 1e6, 10.0), Member(3, 13, 3e-3, 0.0)]  # member 2 diverges


def test_continuing_from_snapshots_is_exactly_the_uninterrupted_run(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make(dataset)
    straight = MemberTrainer(agent, dataset, SNAPSHOT_MEMBERS)
    straight.train(9)

    first = MemberTrainer(agent, dataset, SNAPSHOT_MEMBERS)
    first.train(5)
    blobs = [snapshot_bytes(first, [0, 1], 5, extra={"config_index": 0}), snapshot_bytes(first, [2, 3], 5)]
    snapshots = [read_snapshot(blobs[0], expected={"config_index": 0}, agent=agent), read_snapshot(blobs[1])]
    assert [s.step for s in snapshots] == [5, 5] and snapshots[0].members == SNAPSHOT_MEMBERS[:2]
    assert int(first.state.diverged_at[2]) >= 0 and snapshots[1].checkpoints[0].metadata["diverged"]
    resumed = MemberTrainer(agent, dataset, SNAPSHOT_MEMBERS, state=snapshot_state(snapshots))
    resume_from_snapshots(resumed, snapshots)
    assert torch.equal(resumed.last_actor_advantages, first.last_actor_advantages)
    del first
    resumed.train(4)
    for name in ("params", "target", "steps", "diverged_at"):
        assert torch.equal(getattr(resumed.state, name), getattr(straight.state, name)), name
    for name in ("exp_avg", "exp_avg_sq", "count"):
        assert torch.equal(getattr(resumed.state.adam, name), getattr(straight.state.adam, name)), name
    assert torch.equal(resumed.last_actor_advantages, straight.last_actor_advantages)
    # The minibatch streams go on identically.
    for a, b in zip(resumed.sampler.sample_indices(32), straight.sampler.sample_indices(32), strict=True):
        assert np.array_equal(a, b)


def test_a_snapshot_of_another_trial_or_a_tampered_one_is_refused(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make(dataset)
    trainer = MemberTrainer(agent, dataset, MEMBERS)
    trainer.train(2)
    blob = snapshot_bytes(trainer, [0, 1], 2, extra={"landscape": "a", "phase": 1, "config_index": 3})
    with pytest.raises(SnapshotError, match="phase=1, but 2 was expected"):
        read_snapshot(blob, expected={"landscape": "a", "phase": 2})
    with pytest.raises(SnapshotError, match="members"):
        read_snapshot(blob, members=MEMBERS[::-1])
    with pytest.raises(SnapshotError, match="agent_config"):
        read_snapshot(blob, agent=make(dataset, TINY.replace(batch_size=64)))
    tampered = bytearray(blob)
    tampered[-7] ^= 0x01
    with pytest.raises(SnapshotError, match="sha256"):
        read_snapshot(bytes(tampered))
    # A snapshot is no member checkpoint, and a member checkpoint no snapshot.
    with pytest.raises(CheckpointError, match="not a member checkpoint"):
        read_member_checkpoint(blob)
    with pytest.raises(SnapshotError, match="not a training snapshot"):
        read_snapshot(member_checkpoint_bytes(trainer, 0))


def test_a_snapshot_written_before_a_config_field_existed_still_continues_its_trial(goal_dataset_factory, monkeypatch):
    """Snapshots from an older version lack later AgentConfig fields (``extractor``): they hold its default, so they
    continue the trial; a real difference in the config is still refused."""
    from gcrl_hpo.agents.config import AgentConfig

    dataset = goal_dataset_factory()
    agent = make(dataset)
    trainer = MemberTrainer(agent, dataset, MEMBERS)
    trainer.train(2)
    full = AgentConfig.to_dict
    with monkeypatch.context() as patch:
        patch.setattr(AgentConfig, "to_dict", lambda self: {k: v for k, v in full(self).items() if k != "extractor"})
        old = snapshot_bytes(trainer, [0, 1], 2)
    assert "extractor" not in read_snapshot(old).checkpoints[0].metadata["agent_config"]
    assert read_snapshot(old, agent=agent).step == 2
    with pytest.raises(SnapshotError, match="agent_config"):
        read_snapshot(old, agent=make(dataset, TINY.replace(expectile=0.7)))


# ---------------------------------------------------------------------------------------------------------------------
# Per-member hyperparameters (Member.hyper)

HYPER_MEMBERS = [
    Member(0, 10, 1e-3, 3.0, hyper={"expectile": 0.6, "tau": 0.05, "w_max": 2.0}),
    Member(1, 11, 3e-4, 20.0),
    Member(
        2, 12, 1e-3, 10.0, hyper={"discount": 0.9, "sampling.value_p_curgoal": 0.5, "sampling.value_p_trajgoal": 0.2}
    ),
]


def test_members_with_hyper_round_trip_and_continue_exactly(tmp_path, goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make(dataset)
    straight = MemberTrainer(agent, dataset, HYPER_MEMBERS)
    straight.train(8)
    first = MemberTrainer(agent, dataset, HYPER_MEMBERS)
    first.train(4)
    paths = [tmp_path / f"member-{m}.safetensors" for m in range(len(HYPER_MEMBERS))]
    for m, path in enumerate(paths):
        save_member_checkpoint(first, m, path)
    checkpoints = [load_member_checkpoint(p) for p in paths]
    assert checkpoints[0].metadata["member"]["hyper"] == [["expectile", 0.6], ["tau", 0.05], ["w_max", 2.0]]
    assert checkpoints[1].metadata["member"]["hyper"] == []
    assert [c.member for c in checkpoints] == HYPER_MEMBERS
    resumed = restore_trainer(agent, dataset, checkpoints)
    assert resumed.hyper.keys() == straight.hyper.keys()
    resumed.train(4)
    assert torch.equal(resumed.state.params, straight.state.params)
    assert torch.equal(resumed.state.target, straight.state.target)
    # A new phase's members (fresh streams) decide the values: without member 0's own, it trains differently.
    plain = [Member(m.init_seed, m.data_seed, m.learning_rate, m.awr_temperature) for m in HYPER_MEMBERS]
    runs = [
        restore_trainer(agent, dataset, [load_member_checkpoint(p) for p in paths], members=ms)
        for ms in (HYPER_MEMBERS, plain)
    ]
    for run in runs:
        run.train(4)
    assert not torch.equal(runs[0].state.params[0], runs[1].state.params[0])
    # Member 1 carries nothing: the config's values, read as float32 [M] tensors in a batch where others carry some
    # (last-bit differences from the float path, e.g. 1 − κ), so equal up to float rounding.
    torch.testing.assert_close(runs[0].state.params[1], runs[1].state.params[1], rtol=1e-4, atol=1e-5)


def test_snapshots_check_member_hyper(goal_dataset_factory):
    dataset = goal_dataset_factory()
    agent = make(dataset)
    trainer = MemberTrainer(agent, dataset, HYPER_MEMBERS)
    trainer.train(2)
    blob = snapshot_bytes(trainer, [0, 1, 2], 2)
    snapshot = read_snapshot(blob, members=HYPER_MEMBERS, agent=agent)
    assert snapshot.members == HYPER_MEMBERS
    changed = [Member(0, 10, 1e-3, 3.0, hyper={"expectile": 0.7, "tau": 0.05, "w_max": 2.0}), *HYPER_MEMBERS[1:]]
    with pytest.raises(SnapshotError, match="members"):
        read_snapshot(blob, members=changed)
    resumed = MemberTrainer(agent, dataset, changed, state=snapshot_state([snapshot]))
    with pytest.raises(SnapshotError, match="trainer trains"):
        resume_from_snapshots(resumed, [snapshot])


def test_a_checkpoint_written_before_member_hyper_existed_reads_as_no_hyper(goal_dataset_factory):
    from gcrl_hpo.training.checkpoint import member_metadata, member_tensors, serialise_with_digest

    dataset = goal_dataset_factory()
    trainer = MemberTrainer(make(dataset), dataset, MEMBERS)
    trainer.train(1)
    metadata = member_metadata(trainer, 1, None, trainer.sampler.get_state())
    del metadata["member"]["hyper"]
    checkpoint = read_member_checkpoint(serialise_with_digest(member_tensors(trainer, 1), metadata))
    assert "hyper" not in checkpoint.metadata["member"]
    assert checkpoint.member == MEMBERS[1] and checkpoint.member.hyper == ()
