"""Expert files: the NumPy policy equals the trained actor, the sha256 refuses tampering, nothing is pickled."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from gcrl_hpo.agents.sac import SAC, SACConfig
from gcrl_hpo.cli.app import app
from gcrl_hpo.expert.policy import (
    TRAIN_COMMAND,
    ExpertError,
    load_expert,
    save_expert,
    sidecar_path,
)
from gcrl_hpo.expert_training.ant_expert import train_ant_experts
from gcrl_hpo.expert_training.train_online import OnlineConfig

CONFIG = SACConfig(actor_hidden=(16, 12), critic_hidden=(8,))


def saved_expert(path: Path, seed: int = 0) -> tuple[SAC, torch.Tensor]:
    agent = SAC(CONFIG, 29, 8)
    params = agent.layout.init([seed]) + 0.2 * torch.randn(1, agent.layout.total, generator=torch.Generator())
    actor = agent.layout.group_slice("actor")
    views = agent.actor_layout.unpack(params[:, actor])
    tensors = {name: view[0].numpy() for name, view in views.items()}
    metadata = {"robot": "ant", "obs_dim": 29, "action_dim": 8, "sac_config": CONFIG.to_dict(), "training": {}}
    save_expert(path, tensors, metadata, sidecar={"members": []})
    return agent, params


def test_the_numpy_policy_is_the_trained_actor_at_temperature_zero(tmp_path):
    path = tmp_path / "ant.safetensors"
    agent, params = saved_expert(path)
    expert = load_expert(path, robot="ant", obs_dim=29, action_dim=8)
    observations = np.random.default_rng(0).normal(size=(7, 29))
    expected = agent.deterministic_actions(agent.layout.unpack(params), torch.tensor(observations[None]).float())[0]
    np.testing.assert_allclose(expert.actions(observations), expected.numpy(), rtol=1e-4, atol=1e-5)
    assert expert.actions(observations[0]).shape == (8,)
    document = json.loads(sidecar_path(path).read_text())
    assert document["file_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert document["metadata"]["sha256"] == expert.metadata["sha256"]
    assert b"pickle" not in path.read_bytes() and path.read_bytes()[8:9] == b"{"  # a safetensors JSON header


def test_tampered_foreign_or_missing_experts_are_refused(tmp_path):
    path = tmp_path / "ant.safetensors"
    saved_expert(path)
    data = path.read_bytes()

    flipped = bytearray(data)
    flipped[-3] ^= 0x01  # one bit of one weight
    (tmp_path / "flipped.safetensors").write_bytes(bytes(flipped))
    with pytest.raises(ExpertError, match="sha256") as error:
        load_expert(tmp_path / "flipped.safetensors")
    assert TRAIN_COMMAND in str(error.value)

    edited = data.replace(b'\\"robot\\": \\"ant\\"', b'\\"robot\\": \\"bug\\"')
    assert edited != data
    (tmp_path / "edited.safetensors").write_bytes(edited)
    with pytest.raises(ExpertError, match="sha256"):
        load_expert(tmp_path / "edited.safetensors")

    with pytest.raises(ExpertError, match="robot='ant'.*'humanoid'"):
        load_expert(path, robot="humanoid")
    with pytest.raises(ExpertError, match="obs_dim"):
        load_expert(path, obs_dim=31)
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ExpertError, match="not a readable"):
        load_expert(tmp_path / "junk.safetensors")
    with pytest.raises(ExpertError, match="not found") as error:
        load_expert(tmp_path / "missing.safetensors")
    assert TRAIN_COMMAND in str(error.value)


def test_training_refuses_an_existing_expert_before_it_starts(tmp_path):
    saved_expert(tmp_path / "ant.safetensors")
    with pytest.raises(ExpertError, match="--force"):
        train_ant_experts([0], OnlineConfig(total_steps=10**9, seed_steps=10), out_dir=tmp_path)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, timeout=300)


def test_expert_train_command_writes_a_verified_expert_with_its_record(tmp_path):
    args = ["data", "expert", "train", "ant", "--steps", "120", "--seed-steps", "100", "--eval-every", "120"]
    args += ["--eval-episodes", "1", "--hidden", "16,16", "--seeds", "2", "--seed", "3", "--threads", "1"]
    result = run_cli(*args, "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "updates/s" in result.stdout and "★" in result.stdout
    expert = load_expert(tmp_path / "ant.safetensors", robot="ant", obs_dim=29, action_dim=8)
    training = expert.metadata["training"]
    assert training["steps"] == 120 and training["updates"] == 21 and training["seeds"] == [3, 4]
    assert training["seed"] in (3, 4) and "data expert train ant" in training["command"]
    assert np.isfinite(training["eval_return_mean"]) and training["eval_episodes"] == 1
    assert set(expert.metadata["versions"]) >= {"gcrl_hpo", "torch", "ogbench", "mujoco", "gymnasium"}
    document = json.loads((tmp_path / "ant.json").read_text())
    assert [m["seed"] for m in document["members"]] == [3, 4]
    assert document["members"][document["selected_member"]]["seed"] == training["seed"]
    assert document["members"][0]["curve"]["eval"][-1]["env_steps"] == 120
    assert document["members"][0]["curve"]["log"][-1]["updates"] == 21

    # Refusals, in-process (they stop before anything is trained).
    again = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert again.exit_code == 2 and "--force" in again.output
    other = CliRunner().invoke(app, ["data", "expert", "train", "humanoid", "--out", str(tmp_path)])
    assert other.exit_code == 2 and "40M" in other.output
