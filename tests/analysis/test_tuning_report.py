"""The tuning report: best per phase, the incumbent trajectory (member-steps, batch-deduplicated seconds, the
later-phase rule), the comparison with a landscape, and ``gcrl-hpo report`` on a real tiny tuning study."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

from gcrl_hpo.analysis.synthetic import build_synthetic_landscape
from gcrl_hpo.analysis.tuning import TRIAL_COLUMNS, tuning_trials
from gcrl_hpo.analysis.tuning_trajectory import (
    best_per_phase,
    compare_with_landscape,
    incumbent_trajectory,
    trajectory_highlights,
)
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr

AXES = ["learning_rate", "expectile"]
T0 = datetime(2025, 1, 1, 12, 0, 0)


def trial(phase, number, config, success, r_dist, worker, seconds, minute, start, end, lr=1e-3, expectile=0.7):
    success, r_dist = tuple(success), tuple(r_dist)
    return {
        "phase": phase,
        "start_step": start,
        "end_step": end,
        "phase_complete": True,
        "trial_number": number,
        "config_index": config,
        "learning_rate": lr,
        "expectile": expectile,
        "value": float(np.mean(success)),
        "r_dist_mean": float(np.mean(r_dist)),
        "seed_std": float(np.std(success)),
        "seeds": tuple(range(len(success))),
        "success": success,
        "r_dist": r_dist,
        "train_seconds": (seconds,) * len(success),
        "worker": worker,
        "datetime_complete": T0 + timedelta(minutes=minute),
        "resumed_from_step": None,
    }


@pytest.fixture
def study() -> pd.DataFrame:
    """Two phases: 0→10 and 10→30 steps, 2 seeds. Completion order differs from trial order (trial 1 before 0).

    Batches (phase, worker, train_seconds[0]): (1,A,5) = trials 0,1; (1,B,5) = trial 2 (same seconds, other worker);
    (1,A,7) = trials 3,4; (2,A,5) = trials 5,6 (same worker and seconds as a phase-1 batch, other phase);
    (2,A,8) = trial 7 (equal result to trial 6)."""
    rows = [
        trial(1, 0, 0, (0.4, 0.6), (0.3, 0.3), "A", 5.0, 2, 0, 10, lr=1e-4),
        trial(1, 1, 1, (0.6, 0.8), (0.4, 0.4), "A", 5.0, 1, 0, 10, lr=2e-4),
        trial(1, 2, 2, (0.7, 0.7), (0.5, 0.5), "B", 5.0, 3, 0, 10, lr=3e-4),  # ties trial 1 on S̄, better R_dist
        trial(1, 3, 3, (1.0, 0.8), (0.1, 0.1), "A", 7.0, 4, 0, 10, lr=4e-4, expectile=0.9),
        trial(1, 4, 4, (0.2, 0.2), (0.2, 0.2), "A", 7.0, 5, 0, 10, lr=5e-4),
        trial(2, 5, 3, (0.3, 0.5), (0.2, 0.2), "A", 5.0, 6, 10, 30, lr=4e-4, expectile=0.9),  # < 0.9, but phase 2
        trial(2, 6, 2, (0.5, 0.7), (0.6, 0.6), "A", 5.0, 7, 10, 30, lr=3e-4),
        trial(2, 7, 4, (0.6, 0.6), (0.6, 0.6), "A", 8.0, 8, 10, 30, lr=5e-4),  # equal key to trial 6: no change
    ]
    columns = [*TRIAL_COLUMNS[:6], *AXES, *TRIAL_COLUMNS[6:]]
    return pd.DataFrame(rows, columns=columns).sample(frac=1.0, random_state=3)  # input order must not matter


def test_trajectory_counts_phase_steps_each_batch_once_and_later_phases_win(study):
    trajectory = incumbent_trajectory(study, AXES)
    # Completion order: by datetime_complete, not by trial number.
    assert trajectory["trial_number"].tolist() == [1, 0, 2, 3, 4, 5, 6, 7]
    assert trajectory["cum_trials"].tolist() == list(range(1, 9))
    # Member-steps: 2 seeds × 10 steps in phase 1, 2 × (30 − 10) = 40 in phase 2 (not 2 × end_step = 60).
    expected_steps = np.cumsum([20] * 5 + [40] * 3).tolist()
    assert trajectory["cum_member_steps"].tolist() == expected_steps
    assert expected_steps[-1] == 220
    # Seconds: each batch once, at its first completion: (1,A,5)=5, (1,B,5)=5, (1,A,7)=7, (2,A,5)=5, (2,A,8)=8.
    assert trajectory["batch_seconds"].tolist() == [5.0, 0.0, 5.0, 7.0, 0.0, 5.0, 0.0, 8.0]
    assert trajectory["cum_seconds"].tolist() == [5.0, 5.0, 10.0, 17.0, 17.0, 22.0, 22.0, 30.0]
    per_trial_sum = float(sum(t[0] for t in study["train_seconds"]))
    assert per_trial_sum == 47.0 and trajectory["cum_seconds"].iloc[-1] == 30.0  # not counting a shared batch twice
    # Incumbent: trial 1; kept by trial 0 (0.5 < 0.7); trial 2 ties on S̄ with better R_dist; trial 3 (0.9);
    # trial 5 (phase 2, 0.4) beats the phase-1 0.9; trial 6 (0.6); trial 7 equals trial 6 and keeps it.
    assert trajectory["incumbent_trial"].tolist() == [1, 1, 2, 3, 3, 5, 6, 6]
    assert trajectory["incumbent_changed"].tolist() == [True, False, True, True, False, True, True, False]
    assert trajectory["incumbent_phase"].tolist() == [1, 1, 1, 1, 1, 2, 2, 2]
    assert trajectory["incumbent_value"].tolist() == pytest.approx([0.7, 0.7, 0.7, 0.9, 0.9, 0.4, 0.6, 0.6])
    # Ranking by value alone across phases would have kept trial 3 (0.9) to the end.
    assert trajectory["incumbent_trial"].iloc[-1] != int(study.loc[study["value"].idxmax(), "trial_number"])
    assert trajectory["incumbent_seed_std"].iloc[3] == pytest.approx(0.1)  # (1.0, 0.8): ddof 0
    assert trajectory["incumbent_learning_rate"].tolist()[-1] == pytest.approx(3e-4)
    highlights = trajectory_highlights(trajectory)
    assert highlights["order"].tolist() == [1, 3, 4, 6, 7, 8]  # first, every change, last


def test_best_per_phase_numbers(study):
    best = best_per_phase(study, AXES)
    assert best["phase"].tolist() == [1, 2]
    assert best["trial_number"].tolist() == [3, 6]  # phase 2: trials 6 and 7 tie on S̄ and R_dist; lower config
    assert best["configurations"].tolist() == [5, 3]
    assert best["value"].tolist() == pytest.approx([0.9, 0.6])
    assert best["seed_std"].tolist() == pytest.approx([0.1, 0.1])  # ddof 0 (ddof 1 would be 0.141)
    assert best["r_dist_mean"].tolist() == pytest.approx([0.1, 0.6])
    assert best["expectile"].tolist() == pytest.approx([0.9, 0.7])
    assert best["member_steps"].tolist() == [100, 120]
    assert best[["start_step", "end_step"]].values.tolist() == [[0, 10], [10, 30]]


def test_comparison_uses_the_landscapes_last_phase_and_all_its_steps(study):
    rows = []
    # A 4-configuration landscape with 2 seeds: phase 1 0→10, phase 2 10→30; its phase-1 best (0.95) is higher than
    # its phase-2 best (0.65 ± 0.1), which is the one compared.
    for config, s1 in enumerate([(0.9, 1.0), (0.2, 0.2), (0.1, 0.1), (0.3, 0.3)]):
        rows.append(trial(1, config, config, s1, (0.1, 0.1), "G", 3.0, config, 0, 10, lr=10.0**-config))
    for config, s2 in enumerate([(0.5, 0.5), (0.55, 0.75), (0.1, 0.1), (0.2, 0.2)]):
        rows.append(trial(2, 4 + config, config, s2, (0.2, 0.2), "G", 3.0, 10 + config, 10, 30, lr=10.0**-config))
    landscape = pd.DataFrame(rows, columns=study.columns)
    result = compare_with_landscape(study, landscape, AXES)
    assert (result["landscape_phase"], result["landscape_trial"], result["landscape_config"]) == (2, 5, 1)
    assert result["landscape_value"] == pytest.approx(0.65) and result["landscape_seed_std"] == pytest.approx(0.1)
    assert result["landscape_params"]["learning_rate"] == pytest.approx(0.1)
    assert (result["tuning_phase"], result["tuning_trial"]) == (2, 6)
    assert result["tuning_value"] == pytest.approx(0.6)
    assert result["landscape_member_steps"] == 4 * 2 * 10 + 4 * 2 * 20 == 240
    assert result["tuning_member_steps"] == 220
    assert result["member_steps_ratio"] == pytest.approx(220 / 240)
    assert result["difference"] == pytest.approx(-0.05)
    assert result["within_one_std"] is True and result["verdict"] == "within one seed-std"
    tighter = landscape.copy()
    tighter.at[tighter.index[5], "success"] = (0.7, 0.8)  # 0.75 ± 0.05: the tuner's 0.6 is 0.15 below
    tighter.at[tighter.index[5], "value"] = 0.75
    worse = compare_with_landscape(study, tighter, AXES)
    assert worse["within_one_std"] is False and worse["verdict"] == "worse by more than one seed-std"


# ---------------------------------------------------------------------------------------------------------------------
# End to end: `gcrl-hpo tune` then `gcrl-hpo report` on a real tiny tuning study

NAME = "pointmaze-medium-navigate-v0"
SPEC = """
name = "tunetiny"
agent = "gcivl"
dataset = "pointmaze-medium-navigate-v0"
dataset_dir = "{data}"
seeds = 2
[phases]
steps = [10, 20]
[evaluation]
episodes_per_task = 1
max_episode_steps = 20
[agent_config]
actor_hidden = [8, 8]
value_hidden = [8, 8]
batch_size = 16
[worker]
members_per_worker = 4
[search_space.expectile]
low = 0.6
high = 0.95
[tuning]
sampler = "tpe"
trials = 4
"""


def cli(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "COLUMNS": "200", "MPLBACKEND": "Agg"}
    env.pop("GCRL_HPO_STORAGE", None)
    env.pop("GCRL_HPO_ARTIFACTS", None)
    script = Path(sys.executable).with_name("gcrl-hpo")
    return subprocess.run([str(script), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)


def test_report_on_a_real_tuning_study(tmp_path):
    generate_dataset(NAME, episodes=3, dataset_dir=tmp_path / "data", max_episode_steps=200)
    (tmp_path / "spec.toml").write_text(SPEC.format(data=tmp_path / "data"))
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    where = ["--storage", url, "--artifacts", str(tmp_path / "artifacts")]
    tuned = cli("tune", "spec.toml", *where, cwd=tmp_path)
    assert tuned.returncode == 0, tuned.stderr
    # A landscape on the same storage to compare with: 4 configurations, 2 phases of 10 steps, 2 seeds.
    success = np.array(
        [[[0.0, 0.0], [0.5, 1.0], [0.0, 0.5], [0.0, 0.0]], [[0.0, 0.0], [1.0, 0.5], [0.0, 0.0], [0.5, 0.5]]]
    )
    build_synthetic_landscape(url, "gridtiny", n_configs=4, n_phases=2, n_seeds=2, success=success, phase_length=10)

    out = tmp_path / "report"
    result = cli("report", "tunetiny", "--out", str(out), "--compare", "gridtiny", *where, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "best configuration per phase" in result.stdout and "final incumbent" in result.stdout
    for path in (
        "index.md",
        "tuning.json",
        "tables/best_per_phase.csv",
        "tables/best_per_phase.md",
        "tables/incumbent_trajectory.csv",
        "tables/incumbent_trajectory.md",
        "tables/landscape_comparison.csv",
        "tables/landscape_comparison.md",
        "figures/incumbent_tunetiny.png",
        "figures/incumbent_tunetiny.pdf",
    ):
        assert (out / path).is_file() and (out / path).stat().st_size > 0, path
    index = (out / "index.md").read_text()
    assert "Best configuration per phase" in index and "Incumbent trajectory" in index and "gridtiny" in index

    # The storage, read directly: each phase's COMPLETE trials; the best by S̄, then R_dist, then config index.
    storage = open_storage(url, create=False)
    expected, all_trials = [], []
    for phase in (1, 2):
        study = optuna.load_study(study_name=f"tunetiny/phase-{phase}", storage=storage)
        done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
        all_trials += [(phase, t) for t in done]

        def key(t):
            return (-t.value, -np.mean(t.user_attrs[TrialAttr.R_DIST]), t.user_attrs[TrialAttr.CONFIG_INDEX])

        top = min(done, key=key)
        expected.append((phase, len(done), top))
    best = pd.read_csv(out / "tables" / "best_per_phase.csv")
    assert best["phase"].tolist() == [1, 2]
    assert best["configurations"].tolist() == [4, 2]  # 4 proposals, ⌈4 / 3⌉ = 2 promoted
    for (phase, count, top), (_, row) in zip(expected, best.iterrows(), strict=True):
        assert row["phase"] == phase and row["configurations"] == count
        assert row["trial_number"] == top.number and row["config_index"] == top.user_attrs[TrialAttr.CONFIG_INDEX]
        assert row["value"] == pytest.approx(top.value)
        assert row["seed_std"] == pytest.approx(np.std(top.user_attrs[TrialAttr.SUCCESS]))
        assert row["r_dist_mean"] == pytest.approx(np.mean(top.user_attrs[TrialAttr.R_DIST]))
        for axis in ("learning_rate", "awr_temperature", "expectile"):
            assert row[axis] == pytest.approx(top.params[axis])
    trajectory = pd.read_csv(out / "tables" / "incumbent_trajectory.csv")
    assert len(trajectory) == len(all_trials) == 6
    assert trajectory["cum_member_steps"].iloc[-1] == 4 * 2 * 10 + 2 * 2 * 10
    batches = {(p, t.user_attrs[TrialAttr.WORKER], t.user_attrs[TrialAttr.TRAIN_SECONDS][0]) for p, t in all_trials}
    assert trajectory["cum_seconds"].iloc[-1] == pytest.approx(sum(b[2] for b in batches))
    assert trajectory["incumbent_phase"].iloc[-1] == 2
    assert trajectory["incumbent_trial"].iloc[-1] == expected[1][2].number
    document = json.loads((out / "tuning.json").read_text())
    comparison = document["comparison"]
    assert comparison["landscape_phase"] == 2 and comparison["landscape_config"] == 1
    assert comparison["landscape_value"] == pytest.approx(0.75) and comparison["landscape_seed_std"] == 0.25
    assert comparison["landscape_member_steps"] == 4 * 2 * 10 * 2
    assert comparison["member_steps_ratio"] == pytest.approx(120 / 160)
    assert comparison["within_one_std"] == (abs(expected[1][2].value - 0.75) <= 0.25)
    frame, axes = tuning_trials(storage, "tunetiny")
    assert axes == ["learning_rate", "awr_temperature", "expectile"] and len(frame) == 6

    # A landscape keeps its own report; --compare on it, or a tuning study among several names, is refused.
    refused = cli("report", "gridtiny", "--out", str(tmp_path / "r2"), "--compare", "tunetiny", *where, cwd=tmp_path)
    assert refused.returncode == 2 and "tuning study" in refused.stderr
    mixed = cli("report", "tunetiny", "gridtiny", "--out", str(tmp_path / "r3"), *where, cwd=tmp_path)
    assert mixed.returncode == 2 and "on its own" in mixed.stderr
