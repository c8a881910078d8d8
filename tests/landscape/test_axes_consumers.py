"""Consumers of a trial's whole configuration on d-dimensional landscapes: ``gcrl-hpo diagnose`` and ``gcrl-hpo plan``.

``diagnose`` recomputes, from the stored checkpoints, exactly the diagnostics the workers stored: each member with its
own w_max, each configuration with the agent of its own network structure, tuning studies (no design) by their
params. ``plan`` measures the costliest structure a landscape trains.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.analysis.diagnose import diagnose_landscape
from gcrl_hpo.analysis.diagnose_settings import DiagnoseSettings
from gcrl_hpo.cli.console import console
from gcrl_hpo.cli.plan import render_plan
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.landscape.design import landscape_design
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.metrics.awr_concentration import awr_concentration
from gcrl_hpo.metrics.diagnostic_names import DIAGNOSTIC_NAMES
from gcrl_hpo.orchestration.phase_job import point_config
from gcrl_hpo.orchestration.plan import (
    MeasurementCache,
    batch_sizes,
    costliest_config,
    plan_landscape,
    structure_batches,
)
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.orchestration.tuning import tune
from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
from gcrl_hpo.storage.raw_arrays import read_diagnostics_npz
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import StudyAttr, TrialAttr
from gcrl_hpo.training.checkpoint import read_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"
PROBE = {"batches": 2, "batch_size": 16, "negatives": 7}
W_MAX = {"w_max": {"low": 1.0, "high": 3.0}}  # far below the base 100: the clip bites
WIDTH = {"value_width": {"low": 8, "high": 16, "type": "int", "step": 8}}


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("data")
    generate_dataset(NAME, episodes=3, dataset_dir=directory, max_episode_steps=200)
    return directory


def spec_dict(dataset_dir: Path, name: str, space: dict, steps=(10,), size: int = 4, members: int = 8) -> dict:
    return {
        "name": name,
        "agent": "gcivl",
        "dataset": NAME,
        "dataset_dir": str(dataset_dir),
        "seeds": 2,
        "design": {"size": size},
        "phases": {"steps": list(steps)},
        "evaluation": {"episodes_per_task": 1, "max_episode_steps": 20},
        "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
        "worker": {"members_per_worker": members},
        "diagnostics": PROBE,
        "search_space": space,
    }


def _run(tmp_path_factory, spec):
    root = tmp_path_factory.mktemp(spec.name)
    url, artifacts = f"sqlite:///{root / 'db.sqlite'}", str(root / "artifacts")
    run_landscape(spec, url, artifacts, workers=1)
    return spec, url, artifacts


@pytest.fixture(scope="module")
def w_max_landscape(tmp_path_factory, dataset_dir):
    """(η, α, w_max): 4 configurations × 2 seeds in one batch, every member with its own w_max; two phases."""
    return _run(tmp_path_factory, spec_from_dict(spec_dict(dataset_dir, "wmax", W_MAX, steps=(10, 20))))


@pytest.fixture(scope="module")
def width_landscape(tmp_path_factory, dataset_dir):
    """(η, α, value_width ∈ {8, 16}): each width trains in its own batch, with its own parameter shapes."""
    return _run(tmp_path_factory, spec_from_dict(spec_dict(dataset_dir, "width", WIDTH)))


def _completed(url, spec, phase):
    study = optuna.load_study(study_name=spec.study_name(phase), storage=url)
    return study, [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]


def _assert_recomputed_equals_stored(study, trials):
    configs = study.user_attrs[StudyAttr.RECOMPUTED_DIAGNOSTICS]["configs"]
    assert sorted(configs) == sorted(str(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in trials)
    for trial in trials:
        entry = configs[str(trial.user_attrs[TrialAttr.CONFIG_INDEX])]
        assert entry["trial_number"] == trial.number
        stored = trial.user_attrs[TrialAttr.DIAGNOSTICS]
        for name in DIAGNOSTIC_NAMES:  # the same checkpoints, configuration and probe → the same numbers
            np.testing.assert_allclose(entry["diagnostics"][name], stored[name], rtol=1e-5, err_msg=name)
    return configs


def test_diagnose_clips_each_member_at_its_own_w_max_as_its_worker_did(w_max_landscape):
    spec, url, artifacts = w_max_landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    summary = diagnose_landscape(storage, store, spec.name, DiagnoseSettings.from_spec(spec, geometry_size=4))
    assert [(p.phase, p.recomputed, p.skipped) for p in summary.phases] == [(1, 4, {}), (2, 4, {})]
    base = spec.agent_config().w_max
    assert summary.settings["w_max"] == base == 100.0
    design = {p.index: p for p in landscape_design(spec)}
    differs = 0
    for phase in (1, 2):
        study, trials = _completed(url, spec, phase)
        configs = _assert_recomputed_equals_stored(study, trials)
        for trial in trials:
            index = int(trial.user_attrs[TrialAttr.CONFIG_INDEX])
            w_max = point_config(spec, design[index]).w_max
            assert 1.0 <= w_max <= 3.0 and trial.params["w_max"] == pytest.approx(w_max)
            ref = configs[str(index)]["artifact"]
            arrays = read_diagnostics_npz(download_bytes(store, ref["artifact_id"], ref["sha256"]))
            np.testing.assert_array_equal(np.broadcast_to(arrays["w_max"], (2,)), [w_max, w_max])
            # The clip matters: the base w_max would have given other weights (so the test can fail).
            alpha = trial.params["awr_temperature"]
            for seed in range(2):
                adv = arrays["adv_matched"][seed, : PROBE["batch_size"]]
                own = awr_concentration(adv, alpha, w_max).saturation
                assert own == pytest.approx(arrays["saturation_per_batch"][seed, 0])
                differs += own != awr_concentration(adv, alpha, base).saturation
    assert differs > 0


def test_diagnose_loads_each_width_with_its_own_shapes(width_landscape, dataset_dir):
    spec, url, artifacts = width_landscape
    storage, store = open_storage(url), open_artifact_store(artifacts)
    study, trials = _completed(url, spec, 1)
    widths = {int(t.user_attrs[TrialAttr.CONFIG_INDEX]): t.params["value_width"] for t in trials}
    assert sorted(set(widths.values())) == [8, 16]
    summary = diagnose_landscape(storage, store, spec.name, DiagnoseSettings.from_spec(spec, geometry_size=4))
    (phase,) = summary.phases
    assert phase.recomputed == 4 and phase.skipped == {}  # no checkpoint refused for its shapes
    _assert_recomputed_equals_stored(study, trials)
    # The score geometry of the best configuration, with its own network.
    best = study.user_attrs[StudyAttr.BEST]
    geometry = summary.geometries[1]
    assert geometry.config_index == best["config_index"] and np.isfinite(geometry.score).all()
    for trial in trials:  # every checkpoint really has its own width
        ref = trial.user_attrs[TrialAttr.CHECKPOINTS][0]
        checkpoint = read_member_checkpoint(download_bytes(store, ref["artifact_id"], ref["sha256"]))
        width = widths[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])]
        assert tuple(checkpoint.metadata["agent_config"]["value_hidden"]) == (width, width)
        config = spec.agent_config().replace(value_hidden=(width, width))
        assert checkpoint.tensors["params"].numel() == make_agent("gcivl", config, 2, 2).layout.total


def test_diagnose_reads_a_tuning_study_s_configurations_from_its_params(tmp_path, dataset_dir):
    data = spec_dict(dataset_dir, "tunediag", {**W_MAX, **WIDTH}, steps=(10, 20), members=4)
    data.pop("design")
    data["tuning"] = {"sampler": "random", "trials": 4, "reduction": 2}
    spec = spec_from_dict(data)
    url, artifacts = f"sqlite:///{tmp_path / 'db.sqlite'}", str(tmp_path / "artifacts")
    tune(spec, url, artifacts)
    storage, store = open_storage(url), open_artifact_store(artifacts)
    summary = diagnose_landscape(storage, store, spec.name, DiagnoseSettings.from_spec(spec, geometry_size=4))
    assert [(p.phase, p.recomputed, p.skipped) for p in summary.phases] == [(1, 4, {}), (2, 2, {})]
    for phase in (1, 2):
        study, trials = _completed(url, spec, phase)
        assert study.user_attrs[StudyAttr.DESIGN] == []
        _assert_recomputed_equals_stored(study, trials)


def test_plan_measures_the_costliest_structure_and_batches_by_structure(dataset_dir):
    flat = spec_from_dict(spec_dict(dataset_dir, "flat", W_MAX))
    # Per-member axes change no cost: the base configuration, one structure.
    assert costliest_config(flat) == (flat.agent_config(), {})
    assert structure_batches(flat) == [8]
    space = {
        **W_MAX,
        "actor_width": {"low": 8, "high": 32, "type": "int", "step": 24},
        "batch_size": {"low": 8, "high": 32, "type": "int", "step": 24},
    }
    data = spec_dict(dataset_dir, "costly", space, size=8, members=6)  # claims of ≤ 3 configurations
    del data["agent_config"]["batch_size"]  # an axis now
    spec = spec_from_dict(data)
    design = landscape_design(spec)
    config, values = costliest_config(spec)
    widths = [p.values["actor_width"] for p in design]
    batches = [p.values["batch_size"] for p in design]
    assert values == {"batch_size": max(batches), "actor_width": max(widths)}
    assert config.actor_hidden == (max(widths),) * 2 and config.batch_size == max(batches)
    assert config.value_hidden == (8, 8) and config.w_max == spec.agent_config().w_max
    # The worker claims whole configurations of one structure: replay its claims over the design.
    keys = [(p.values["actor_width"], p.values["batch_size"]) for p in design]
    expected, left = [], list(range(len(design)))
    while left:
        first = left[0]
        claim = [i for i in left if keys[i] == keys[first]][:3]
        expected.append(2 * len(claim))
        left = [i for i in left if i not in claim]
    assert structure_batches(spec) == expected and sum(expected) == 16
    assert len(set(keys)) < len(keys) and expected != batch_sizes(8, 2, 6) == [6, 6, 4]  # structures repeat
    plan = plan_landscape(spec, measure_steps=1, measure_seconds=0.0, cache=MeasurementCache())
    cheap = plan_landscape(flat, measure_steps=1, measure_seconds=0.0, cache=MeasurementCache())
    assert plan.structure == (("batch_size", max(batches)), ("actor_width", max(widths)))
    assert plan.memory.params_per_member > cheap.memory.params_per_member
    agent = make_agent("gcivl", config, 2, 2)
    assert plan.memory.params_per_member == agent.layout.total
    assert plan.phases[0].batches == tuple(expected) and plan.batch_members == max(expected)
    assert any("costliest structure" in note for note in plan.notes)
    assert any(label == "costliest structure" for label, _ in plan.rows())
    assert plan.to_dict()["structure"] == {"batch_size": max(batches), "actor_width": max(widths)}
    assert cheap.structure == () and "structure" not in cheap.to_dict()
    with console.capture() as captured:  # gcrl-hpo plan's tables name the structure measured
        render_plan(plan)
    assert f"actor_width = {max(widths)}" in captured.get() and "costliest structure" in captured.get()
    with console.capture() as captured:
        render_plan(cheap)
    assert "costliest" not in captured.get()
    assert not any("costliest" in note for note in cheap.notes)
