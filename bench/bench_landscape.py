"""Overhead of the landscape machinery, and the speed-up of 2 local workers over 1, measured in one run.

A tiny landscape (GCIVL on a generated pointmaze-medium dataset, 8 configurations × 2 seeds, 2 phases) runs through
``gcrl-hpo run`` as a subprocess, exactly as a user starts it, once with 1 worker and once with 2, each on a fresh
SQLite storage and artifact folder. From the storage, the time each claimed batch spent training and evaluating is
summed (trials of one batch share their timings); everything else — process start, imports, storage, artifacts,
checkpoint (de)serialisation, the manager, polling — is overhead.

Run: ``.venv/bin/python bench/bench_landscape.py``. Goal: overhead ≤ 10 % of wall time with 1 worker.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPEC = """
name = "bench"
agent = "gcivl"
dataset = "pointmaze-medium-navigate-v0"
dataset_dir = "{data}"
seeds = 2
[design]
size = 8
[phases]
steps = [{p1}, {p2}]
[evaluation]
episodes_per_task = 1
max_episode_steps = 200
[agent_config]
actor_hidden = [64, 64]
value_hidden = [64, 64]
batch_size = 256
[worker]
members_per_worker = 8
"""


def run(root: Path, workers: int) -> tuple[float, float, float]:
    """(wall seconds, Σ training seconds, Σ evaluation seconds) of one landscape run."""
    import optuna

    from gcrl_hpo.storage.rdb import open_storage

    folder = root / f"workers{workers}"
    folder.mkdir()
    url = f"sqlite:///{folder / 'gcrl_hpo.db'}"
    script = Path(sys.executable).with_name("gcrl-hpo")
    env = {**os.environ, "MUJOCO_GL": "egl"}
    start = time.perf_counter()
    command = [str(script), "run", str(root / "spec.toml"), "--storage", url, "--artifacts", str(folder / "artifacts")]
    subprocess.run([*command, "--workers", str(workers)], check=True, env=env, capture_output=True)
    wall = time.perf_counter() - start
    storage = open_storage(url)
    batches = {}
    for phase in (1, 2):
        for trial in optuna.load_study(study_name=f"bench/phase-{phase}", storage=storage).get_trials():
            if trial.state == optuna.trial.TrialState.COMPLETE:
                attrs = trial.user_attrs
                key = (phase, attrs["worker"], attrs["train_seconds"][0], attrs["eval_seconds"][0])
                batches[key] = (attrs["train_seconds"][0], attrs["eval_seconds"][0])
    return wall, sum(t for t, _ in batches.values()), sum(e for _, e in batches.values())


def main() -> None:
    from gcrl_hpo.data.generation import generate_dataset

    steps = (600, 1200) if "--quick" not in sys.argv else (100, 200)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        generate_dataset("pointmaze-medium-navigate-v0", episodes=5, dataset_dir=root / "data")
        (root / "spec.toml").write_text(SPEC.format(data=root / "data", p1=steps[0], p2=steps[1]))
        print(f"tiny landscape: 8 configs × 2 seeds, phases {steps}, 64×64, batch 256, 8 members per worker batch")
        print(f"{'workers':>7} {'wall s':>7} {'train s':>8} {'eval s':>7} {'overhead':>9}")
        walls = {}
        for workers in (1, 2):
            wall, train, evaluation = run(root, workers)
            walls[workers] = wall
            # With 2 workers the batches overlap in time: overhead is only meaningful for 1 worker.
            overhead = f"{1 - (train + evaluation) / wall:9.1%}" if workers == 1 else f"{'(overlap)':>9}"
            print(f"{workers:>7} {wall:7.1f} {train:8.1f} {evaluation:7.1f} {overhead}")
        print(f"speed-up of 2 workers over 1: {walls[1] / walls[2]:.2f}×")


if __name__ == "__main__":
    main()
