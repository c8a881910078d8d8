"""The data commands end to end, as a user runs them: a subprocess of the installed console script."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

NAME = "pointmaze-medium-navigate-v0"


def run_cli(*args: str, env_extra: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200", **(env_extra or {})}
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, timeout=300)


def test_generate_then_inspect_then_refuse_overwrite(tmp_path):
    result = run_cli(
        "data", "generate", NAME, "--episodes", "3", "--max-episode-steps", "60", "--dataset-dir", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    assert "episodes/s" in result.stdout
    train = tmp_path / f"{NAME}.npz"
    before = train.read_bytes()

    result = run_cli("data", "inspect", NAME, env_extra={"GCRL_HPO_DATASET_DIR": str(tmp_path)})
    assert result.returncode == 0, result.stderr
    assert "transitions" in result.stdout and "passed" in result.stdout
    assert "177" in result.stdout  # 3 episodes × 59 transitions

    result = run_cli("data", "generate", NAME, "--episodes", "3", "--dataset-dir", str(tmp_path))
    assert result.returncode == 2
    assert "--force" in result.stderr
    assert train.read_bytes() == before


def test_inspect_reports_a_broken_file_and_exits_2(tmp_path):
    path = tmp_path / f"{NAME}.npz"
    np.savez_compressed(path, observations=np.zeros((4, 2), np.float32), terminals=np.array([0, 0, 0, 1], bool))
    result = run_cli("data", "inspect", str(path))
    assert result.returncode == 2
    assert "actions" in result.stderr and "missing key" in result.stderr
    assert "Traceback" not in result.stderr


def test_missing_dataset_names_the_generate_command(tmp_path):
    result = run_cli("data", "inspect", "cube-single-play-v0", "--dataset-dir", str(tmp_path))
    assert result.returncode == 2
    assert "gcrl-hpo data generate cube-single-play-v0" in result.stderr


def test_list_shows_generatable_and_present(tmp_path):
    result = run_cli("data", "list", "--dataset-dir", str(tmp_path))
    assert result.returncode == 0
    assert "cube-single-play-v0" in result.stdout and "expert policy" in result.stdout
