"""Member checkpoints: exact continuation, checksum and identity checks, no pickle."""

from __future__ import annotations

import json

import pytest
import torch

from gcrl_hpo.agents import make_agent
from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.checkpoint import (
    CheckpointError,
    load_member_checkpoint,
    restore_trainer,
    save_member_checkpoint,
)
from gcrl_hpo.train import Member, MemberTrainer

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
