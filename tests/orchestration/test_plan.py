"""``plan_landscape`` and ``gcrl-hpo plan``: measured rates, the projection's arithmetic, the CLI, missing data."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from factories import tiny_spec as make_tiny_spec
from typer.testing import CliRunner

from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.cli.app import app
from gcrl_hpo.orchestration.plan import MeasurementCache, batch_sizes, plan_landscape
from gcrl_hpo.orchestration.plan.contention import background_cpus, cpu_slowdown

NAME = "pointmaze-medium-navigate-v0"
SEEDS, DESIGN, MEMBERS_PER_WORKER, WORKERS = 3, 8, 9, 2
STEPS = (30, 70, 100)
EPISODE_STEPS = 30
SPEC_TOML = """
name = "plantiny"
agent = "gcivl"
dataset = "pointmaze-medium-navigate-v0"
dataset_dir = "{data}"
seeds = 2
[design]
size = 4
[phases]
steps = [20, 40]
[evaluation]
episodes_per_task = 1
max_episode_steps = 20
[agent_config]
actor_hidden = [8, 8]
value_hidden = [8, 8]
batch_size = 16
[diagnostics]
batches = 1
batch_size = 16
negatives = 7
[worker]
members_per_worker = 4
"""


def tiny_spec(dataset_dir: Path, **phases) -> object:
    return make_tiny_spec(
        dataset_dir,
        "plan",
        seeds=SEEDS,
        size=DESIGN,
        steps=STEPS,
        phases=phases or None,
        max_episode_steps=EPISODE_STEPS,
        diagnostics={"batches": 1, "batch_size": 16, "negatives": 7},
        members=MEMBERS_PER_WORKER,
    )


@pytest.fixture(scope="module")
def cache():
    return MeasurementCache()


@pytest.fixture(scope="module")
def plan(dataset_dir, cache):
    return plan_landscape(tiny_spec(dataset_dir), workers=WORKERS, measure_steps=2, measure_seconds=0.2, cache=cache)


def test_plan_measures_positive_rates_on_the_real_dataset(plan):
    assert plan.training.member_steps_per_s > 0 and plan.training.members == min(MEMBERS_PER_WORKER, 8)
    assert plan.training.steps >= 2 and not plan.training.compiled
    assert all(rate > 0 for rate in plan.eval_rates.values())
    assert plan.evaluation.env_seconds_per_step > 0 and plan.evaluation.episode_steps == EPISODE_STEPS
    assert plan.diagnostics.seconds_per_member > 0 and plan.diagnostics.pairs > 0
    assert plan.checkpoint.bytes_per_member > 0
    assert plan.memory.one_member_bytes >= plan.memory.state_bytes_per_member > 0
    assert plan.memory.worker_bytes > plan.memory.one_member_bytes
    assert plan.memory.max_members_per_worker is not None and plan.memory.max_members_per_worker >= DESIGN * SEEDS
    assert not plan.synthetic_data and plan.gpu_hours is None  # a CPU plan has no GPU-hours
    assert plan.to_dict()["total"]["seconds"] == pytest.approx(plan.total_seconds)
    assert any(label == "total" for label, _ in plan.rows())


def test_projection_matches_the_arithmetic_done_by_hand(plan, cache, dataset_dir):
    # 8 configs × 3 seeds = 24 members; a worker claims ⌊9 / 3⌋ = 3 configs (9 members): batches 9, 9, 6 —
    # ceil(24 / 9) = 3 (floor would give 2); 2 workers: ceil(3 / 2) = 2 rounds, [9, 9] then [6].
    members = DESIGN * SEEDS
    assert plan.members_per_phase == members == 24
    assert plan.batches_per_phase == math.ceil(members / MEMBERS_PER_WORKER) == 3
    assert plan.rounds_per_phase == math.ceil(3 / WORKERS) == 2
    rate = plan.training.member_steps_per_s
    env_rates = plan.eval_rates
    assert sorted(env_rates) == [6, 9]
    diag, ckpt = plan.diagnostics, plan.checkpoint.seconds_per_member
    episodes_per_member = 1 * 5
    # Two local CPU workers share this machine's cores with the other work measured: every cost is scaled by it.
    s = plan.cpu_slowdown
    assert s == cpu_slowdown(WORKERS, torch.get_num_threads(), plan.background_cpus) >= 1.0

    def eval_seconds(m: int) -> float:  # members × episodes_per_task × 5 tasks × episode length / env steps/s
        return m * episodes_per_member * EPISODE_STEPS / env_rates[m]

    total = 0.0
    for phase, start, end in zip(plan.phases, (0, *STEPS[:-1]), STEPS, strict=True):
        steps = end - start  # 30, 40, 30: not the end step
        assert (phase.start_step, phase.end_step, phase.steps) == (start, end, steps)
        assert phase.batches == (9, 9, 6) and phase.rounds == 2
        assert phase.member_steps == members * steps
        assert phase.train_seconds == pytest.approx(s * (9 * steps / rate + 6 * steps / rate))
        assert phase.eval_seconds == pytest.approx(s * (eval_seconds(9) + eval_seconds(6)))
        build, per = diag.build_seconds, diag.seconds_per_member
        assert phase.diagnostics_seconds == pytest.approx(s * ((build + 9 * per) + (build + 6 * per)))
        assert phase.checkpoint_seconds == pytest.approx(s * 15 * ckpt)
        total += phase.seconds
    lanes = min(9 * episodes_per_member, 256)  # the first batch builds its lanes once per worker
    assert plan.eval_setup_seconds == pytest.approx(lanes * plan.evaluation.setup_seconds_per_lane)
    # Two worker processes start together: their start-up (a fresh interpreter's imports, measured, plus loading the
    # data) counts once; one in-process worker has none.
    assert plan.startup_seconds > cache.worker_import_seconds > 0
    assert plan.total_seconds == pytest.approx(total + plan.eval_setup_seconds + plan.startup_seconds)
    assert plan.member_steps == members * STEPS[-1]
    alone = plan_landscape(tiny_spec(dataset_dir), workers=1, measure_steps=2, measure_seconds=0.2, cache=cache)
    assert alone.startup_seconds == 0.0


@pytest.mark.parametrize(
    ("workers", "plan_threads", "background", "expected"),
    [
        (1, 1, 2.0, 1.0),  # one worker is the measuring process itself: beside the same load, the same speed
        (2, 1, 0.0, 1.0),  # two single-thread workers on two idle cores: a core each, as measured
        (2, 1, 2.0, (2 / 3) / (2 / 4)),  # beside 2 busy cores: 4 threads share 2 cores (measured: 3 threads)
        (2, 1, 1.0, (2 / 2) / (2 / 3)),
        (4, 1, 0.0, 2.0),  # 4 workers of max(1, 2 // 4) = 1 thread on 2 cores
        (2, 2, 0.0, 1.0),  # measured with 2 threads on 2 cores (share 1); run: 2 × 1 thread (share 1)
    ],
)
def test_cpu_slowdown_by_hand(workers, plan_threads, background, expected):
    assert cpu_slowdown(workers, plan_threads, background, cores=2) == pytest.approx(expected)


def test_background_cpus_sees_a_busy_process():
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        busy = background_cpus(1.0)
    finally:
        hog.kill()
        hog.wait()
    assert 0.7 <= busy <= (os.cpu_count() or 1) + 0.1, busy


def test_batches_hold_whole_configurations():
    assert batch_sizes(8, 3, 9) == [9, 9, 6]
    assert batch_sizes(8, 3, 8) == [6, 6, 6, 6]  # 8 members per worker hold 2 configs of 3 seeds
    assert batch_sizes(4, 2, 64) == [8]  # a whole phase in one batch
    assert batch_sizes(64, 5, 320) == [320]


def test_training_state_bytes_follow_the_agent_layout(plan, dataset_dir):
    # GCIVL, hidden [8, 8], LayerNorm, obs 2 (pointmaze xy), action 2. The value ensemble V(s, g) has 2 heads.
    o, a = 2, 2
    head = (2 * o * 8 + 8 + 8 + 8) + (8 * 8 + 8 + 8 + 8) + (8 * 1 + 1)  # w, b, ln scale, ln bias per hidden layer
    value = 2 * head
    actor = (2 * o * 8 + 8) + (8 * 8 + 8) + (8 * a + a)  # no LayerNorm; the mean head
    params = value + actor
    assert params == 436
    agent = make_agent("gcivl", tiny_spec(dataset_dir).agent_config(), o, a)
    assert agent.layout.total == params and agent.target_layout.total == value
    assert plan.memory.params_per_member == params and plan.memory.target_per_member == value
    # params, both Adam moments and the target in float32, and three int64 counters (Adam, steps, diverged_at).
    assert plan.memory.state_bytes_per_member == 4 * (3 * params + value) + 3 * 8


def test_a_calibrated_spec_projects_max_steps_and_the_calibration_run(dataset_dir, cache, plan):
    spec = tiny_spec(dataset_dir, calibrate=True, count=2, max_steps=100, eval_steps=[50, 100])
    calibrated = plan_landscape(spec, workers=WORKERS, measure_steps=2, measure_seconds=0.2, cache=cache)
    assert [(p.start_step, p.end_step) for p in calibrated.phases] == [(0, 50), (50, 100)]
    run = calibrated.calibration
    rate = calibrated.training.member_steps_per_s
    assert run is not None and run.members == SEEDS and run.end_step == 100
    assert run.train_seconds == pytest.approx(SEEDS * 100 / rate)
    assert run.eval_seconds == pytest.approx(2 * calibrated.evaluation.seconds(SEEDS))
    assert calibrated.member_steps == DESIGN * SEEDS * 100 + SEEDS * 100
    assert any("calibrat" in note for note in calibrated.notes)


def _invoke(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "220", "MUJOCO_GL": "egl"}, catch_exceptions=False)


def test_cli_prints_the_tables_and_writes_nothing(tmp_path, dataset_dir, monkeypatch):
    (tmp_path / "spec.toml").write_text(SPEC_TOML.format(data=dataset_dir))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("GCRL_HPO_STORAGE", raising=False)
    data_before = sorted(os.listdir(dataset_dir))
    result = _invoke("plan", "spec.toml", "--workers", "2", "--measure-steps", "1")
    assert result.exit_code == 0, result.output
    for text in ("member-steps/s", "env steps/s", "projected wall time", "largest members_per_worker", "total"):
        assert text in result.stdout, text
    assert "0 → 20" in result.stdout and "20 → 40" in result.stdout, result.stdout
    assert sorted(os.listdir(tmp_path)) == ["spec.toml"]  # no storage/ folder, no database, no artifacts
    assert sorted(os.listdir(dataset_dir)) == data_before


def test_cli_missing_dataset_is_a_clear_error_or_a_synthetic_plan(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    (tmp_path / "spec.toml").write_text(SPEC_TOML.format(data=empty))
    monkeypatch.chdir(tmp_path)
    refused = _invoke("plan", "spec.toml", "--no-synthetic-data")
    assert refused.exit_code == 2
    assert "not found" in refused.stderr and "gcrl-hpo data generate" in refused.stderr
    assert "Traceback" not in refused.output
    result = _invoke("plan", "spec.toml", "--json", "--measure-steps", "1")
    assert result.exit_code == 0, result.output
    assert "synthetic data" in result.stderr  # the note
    data = json.loads(result.stdout)
    assert data["synthetic_data"] is True and data["training"]["member_steps_per_s"] > 0
    assert [p["end_step"] for p in data["phases"]] == [20, 40]
    assert sorted(os.listdir(tmp_path)) == ["empty", "spec.toml"] and not os.listdir(empty)
