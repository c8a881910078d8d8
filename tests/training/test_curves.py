"""Learning curves: what the training loop records, how a resumed curve continues, the intermediate values."""

from __future__ import annotations

import json

import pytest
import torch
from factories import tiny_spec

from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import RolloutEvaluator
from gcrl_hpo.landscape.design import sobol_design
from gcrl_hpo.orchestration.phase_job import build_agent, phase_members, run_phase_job
from gcrl_hpo.training.curves import (
    CURVES_FORMAT,
    CurvesError,
    TrainingCurves,
    curve_every,
    curves_json_bytes,
    intermediate_values,
    read_curves_json,
)
from gcrl_hpo.training.train import MemberTrainer


def test_curve_every_spaces_at_most_200_points():
    assert curve_every(1) == 1
    assert curve_every(200) == 1
    assert curve_every(201) == 2  # ⌈201/200⌉
    assert curve_every(1000) == 5
    assert curve_every(1_000_000) == 5000


def test_a_phase_job_records_the_losses_its_trainer_computes_at_the_curve_steps(dataset_dir):
    """The stored curve of every member is the loss an independent trainer of the same members computes at steps
    every, 2·every, …, and the end (wrong step offsets, rows or seeds change the numbers)."""
    spec = tiny_spec(dataset_dir, steps=(7,), size=2, seeds=2)
    data = load_offline_data(spec.dataset, spec.dataset_dir)
    points = sobol_design(spec.design.size, spec.design.sobol_seed, spec.search_space)
    evaluator = RolloutEvaluator(spec.dataset, max_episode_steps=5)
    try:
        result = run_phase_job(spec, data, 1, points, 0, 7, None, evaluator)
    finally:
        evaluator.close()
    agent = build_agent(spec, data, points)
    trainer = MemberTrainer(agent, data.train, phase_members(spec, 1, points))
    expected = {}
    for step in range(1, 8):
        info = trainer.step()
        expected[step] = info["loss"].tolist()
    assert curve_every(7) == 1
    for position, config in enumerate(result.configs):
        assert len(config.curves) == spec.seeds
        for seed, curve in enumerate(config.curves):
            assert curve["steps"] == list(range(1, 8))
            row = position * spec.seeds + seed
            got = curve["scalars"]["loss"]
            assert got == pytest.approx([expected[t][row] for t in range(1, 8)], rel=1e-6)
            assert {"value/loss", "actor/loss"} <= set(curve["scalars"])
    # Members differ: the second configuration's curve is not the first's.
    assert result.configs[0].curves[0]["scalars"]["loss"] != result.configs[1].curves[0]["scalars"]["loss"]


def test_a_resumed_curve_continues_the_one_it_resumed_with():
    first = TrainingCurves(2)
    first.record(10, {"loss": torch.tensor([1.0, 2.0]), "skipped": torch.zeros(2, 3)})
    first.record(20, {"loss": torch.tensor([3.0, float("nan")])})
    before = [first.member(0), first.member(1)]
    assert before[1] == {"steps": [10, 20], "scalars": {"loss": [2.0, None]}}
    resumed = TrainingCurves(2)
    resumed.resume(before)
    resumed.record(30, {"loss": torch.tensor([5.0, 6.0]), "value/loss": torch.tensor([0.5, 0.25])})
    assert resumed.member(0) == {
        "steps": [10, 20, 30],
        "scalars": {"loss": [1.0, 3.0, 5.0], "value/loss": [None, None, 0.5]},
    }
    assert resumed.member(1)["scalars"]["value/loss"] == [None, None, 0.25]
    with pytest.raises(CurvesError, match="2 members"):
        TrainingCurves(2).resume(before[:1])


def test_intermediate_values_are_the_seed_mean_loss_at_ten_evenly_spaced_steps():
    steps = list(range(100, 2100, 100))  # 20 points
    seed_0 = {"steps": steps, "scalars": {"loss": [float(k) for k in range(20)]}}
    seed_1 = {"steps": steps, "scalars": {"loss": [None if k == 19 else 10.0 * k for k in range(20)]}}
    values = intermediate_values([seed_0, seed_1])
    # Indices round(k·19/9), k = 0..9: 0, 2, 4, 6, 8, 11, 13, 15, 17, 19.
    picks = [0, 2, 4, 6, 8, 11, 13, 15, 17, 19]
    expected = [(steps[i], (i + 10.0 * i) / 2) for i in picks[:-1]] + [(2000, 19.0)]  # the last: seed 0 alone
    assert [step for step, _ in values] == [step for step, _ in expected]
    assert [value for _, value in values] == pytest.approx([value for _, value in expected])
    assert intermediate_values([{"steps": [], "scalars": {}}]) == []


def test_a_curves_artifact_round_trips_and_refuses_what_is_not_one():
    curve = {"steps": [1, 2], "scalars": {"loss": [0.5, None]}}
    blob = curves_json_bytes([0, 1], [curve, curve], landscape="l", phase=2, config_index=3)
    document = read_curves_json(blob)
    assert document["format"] == CURVES_FORMAT and document["phase"] == 2 and document["curves"][1] == curve
    with pytest.raises(CurvesError, match="not JSON"):
        read_curves_json(b"\x00")
    with pytest.raises(CurvesError, match="training-curves"):
        read_curves_json(json.dumps({"format": "other"}).encode())
    bad = json.dumps({"format": CURVES_FORMAT, "seeds": [0], "curves": [{"steps": [1], "scalars": {"x": []}}]})
    with pytest.raises(CurvesError, match="1 points"):
        read_curves_json(bad.encode())
