"""``gcrl-hpo train`` end to end as a subprocess: table, checkpoints that load, clear errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.training.checkpoint import load_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200"}
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, timeout=600)


def test_train_prints_a_seed_table_and_writes_loadable_checkpoints(tmp_path):
    generate_dataset(NAME, episodes=3, dataset_dir=tmp_path / "data", max_episode_steps=200)
    out = tmp_path / "runs"
    result = run_cli(
        "train", "--agent", "gcivl", "--dataset", NAME, "--dataset-dir", str(tmp_path / "data"),
        "--steps", "20", "--seeds", "2", "--hidden", "16,16", "--batch-size", "32", "--episodes", "1",
        "--out", str(out), "--precision", "bf16",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "success" in result.stdout and "R_dist" in result.stdout and "diverged" in result.stdout
    files = sorted(out.glob("*.safetensors"))
    assert len(files) == 2
    checkpoint = load_member_checkpoint(files[1], agent="gcivl", obs_dim=2, action_dim=2)
    assert checkpoint.step == 20 and checkpoint.member.init_seed == 1
    assert checkpoint.metadata["precision"] == "bfloat16"


def test_train_rejects_bad_hidden_and_unknown_agent(tmp_path):
    result = run_cli("train", "--agent", "gcivl", "--dataset", NAME, "--steps", "5", "--hidden", "64,x")
    assert result.returncode == 2 and "--hidden" in result.stderr
    result = run_cli("train", "--agent", "sac", "--dataset", NAME, "--steps", "5")
    assert result.returncode == 2 and "unknown agent" in result.stderr
    result = run_cli("train", "--agent", "gcivl", "--dataset", NAME, "--steps", "5", "--precision", "fp16")
    assert result.returncode == 2
    assert "precision 'fp16' is unknown: choose one of float32, bfloat16, tf32" in result.stderr


def test_train_gcbc_has_no_alpha_and_trains_and_evaluates(tmp_path):
    generate_dataset(NAME, episodes=3, dataset_dir=tmp_path / "data", max_episode_steps=200)
    common = ["--dataset", NAME, "--dataset-dir", str(tmp_path / "data"), "--steps", "20", "--hidden", "16,16"]
    result = run_cli("train", "--agent", "gcbc", *common, "--awr-temperature", "3")
    assert result.returncode == 2 and "gcbc has no α" in result.stderr
    out = tmp_path / "runs"
    result = run_cli("train", "--agent", "gcbc", *common, "--seeds", "2", "--batch-size", "32", "--episodes", "1",
                     "--out", str(out))  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "gcbc on pointmaze-medium-navigate-v0: η=0.0003, 20 steps" in result.stdout and "α" not in result.stdout
    checkpoint = load_member_checkpoint(sorted(out.glob("*.safetensors"))[0], agent="gcbc", obs_dim=2, action_dim=2)
    assert checkpoint.step == 20


def test_train_hiql_acts_through_both_levels(tmp_path):
    generate_dataset(NAME, episodes=3, dataset_dir=tmp_path / "data", max_episode_steps=200)
    out = tmp_path / "runs"
    result = run_cli(
        "train", "--agent", "hiql", "--dataset", NAME, "--dataset-dir", str(tmp_path / "data"), "--steps", "20",
        "--hidden", "16,16", "--batch-size", "32", "--episodes", "1", "--out", str(out),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "hiql on pointmaze-medium-navigate-v0: η=0.0003, α=3, 20 steps" in result.stdout
    checkpoint = load_member_checkpoint(sorted(out.glob("*.safetensors"))[0], agent="hiql", obs_dim=2, action_dim=2)
    assert checkpoint.step == 20
