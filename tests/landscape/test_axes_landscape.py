"""Landscapes over more axes than (η, α), end to end on a real storage: per-member axes batch, structural ones group."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState

from gcrl_hpo.landscape.design import landscape_design
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.orchestration.events import TrialsClaimed
from gcrl_hpo.orchestration.manager import advance, landscape_complete
from gcrl_hpo.orchestration.phase_job import batch_config, phase_members, point_config
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import download_bytes, open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr
from gcrl_hpo.training.checkpoint import read_member_checkpoint

NAME = "pointmaze-medium-navigate-v0"


def axes_spec(dataset_dir: Path, search_space: dict, steps=(10,), size: int = 4, members: int = 8, name="axes"):
    return spec_from_dict(
        {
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
            "search_space": search_space,
        }
    )


def run_to_end(storage, store, spec, events):
    ctx = WorkerContext(storage, store)
    try:
        advance(storage, spec, store)
        while not landscape_complete(storage, spec.name):
            work_once(ctx, spec.name, events.append)
            advance(storage, spec, store)
    finally:
        ctx.close()


def test_an_expectile_axis_batches_its_configurations_and_reaches_the_losses(tmp_path, dataset_dir):
    spec = axes_spec(dataset_dir, {"expectile": {"low": 0.6, "high": 0.95}}, steps=(10, 20))
    design = landscape_design(spec)
    expectiles = [point.values["expectile"] for point in design]
    assert len(set(expectiles)) == 4 and all(0.6 <= e <= 0.95 for e in expectiles)
    # Every configuration can share one batch; its members carry their own expectile (and nothing else).
    assert batch_config(spec, design).expectile == spec.agent_config().expectile
    members = phase_members(spec, 1, design)
    assert [dict(m.hyper) for m in members] == [{"expectile": e} for e in expectiles for _ in range(2)]
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    store = open_artifact_store(str(tmp_path / "artifacts"))
    events: list[dict] = []
    run_to_end(storage, store, spec, events)
    claims = [e.trials for e in events if isinstance(e, TrialsClaimed)]
    assert claims and all(len(c) == 4 for c in claims)  # one batch of all 4 configurations per phase
    for phase in (1, 2):
        study = optuna.load_study(study_name=spec.study_name(phase), storage=storage)
        trials = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
        assert sorted(int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in trials) == [0, 1, 2, 3]
        for trial in trials:
            point = design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])]
            assert trial.params == pytest.approx(point.params)
            assert trial.distributions["expectile"] == FloatDistribution(0.6, 0.95)
            record = trial.user_attrs[TrialAttr.CHECKPOINTS][0]
            checkpoint = read_member_checkpoint(download_bytes(store, record["artifact_id"], record["sha256"]))
            assert dict(checkpoint.member.hyper) == {"expectile": pytest.approx(point.values["expectile"])}


def test_a_width_axis_trains_each_shape_in_its_own_batch_with_its_own_shapes(tmp_path, dataset_dir):
    space = {"value_width": {"low": 8, "high": 16, "type": "int", "step": 8}}
    spec = axes_spec(dataset_dir, space, size=4, members=8)
    design = landscape_design(spec)
    widths = [point.values["value_width"] for point in design]
    assert sorted(set(widths)) == [8, 16]
    with pytest.raises(ValueError, match="structural"):
        batch_config(spec, design)
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    store = open_artifact_store(str(tmp_path / "artifacts"))
    events: list[dict] = []
    run_to_end(storage, store, spec, events)
    study = optuna.load_study(study_name=spec.study_name(1), storage=storage)
    by_number = {t.number: t for t in study.get_trials(deepcopy=False)}
    for claim in (e.trials for e in events if isinstance(e, TrialsClaimed)):
        assert len({by_number[n].params["value_width"] for n in claim}) == 1  # never two shapes in one batch
    for trial in by_number.values():
        assert trial.state == TrialState.COMPLETE
        width = design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])].values["value_width"]
        assert trial.distributions["value_width"] == IntDistribution(8, 16, step=8)
        assert point_config(spec, design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])]).value_hidden == (width,) * 2
        record = trial.user_attrs[TrialAttr.CHECKPOINTS][0]
        checkpoint = read_member_checkpoint(download_bytes(store, record["artifact_id"], record["sha256"]))
        assert tuple(checkpoint.metadata["agent_config"]["value_hidden"]) == (width, width)


def test_three_workers_on_postgresql_train_the_3d_design_once_per_phase(tmp_path, dataset_dir, fresh_postgres_url):
    from gcrl_hpo.orchestration.runner import run_landscape

    space = {"expectile": {"low": 0.6, "high": 0.95}, "sampling.value_p_randomgoal": {"low": 0.1, "high": 0.5}}
    spec = axes_spec(dataset_dir, space, steps=(10, 20), size=8, members=2)  # one configuration per claim
    run_landscape(spec, fresh_postgres_url, str(tmp_path / "artifacts"), workers=3)
    design = landscape_design(spec)
    assert len({tuple(sorted(p.params.items())) for p in design}) == 8  # no repeated configuration
    workers = set()
    for phase in (1, 2):
        study = optuna.load_study(study_name=spec.study_name(phase), storage=fresh_postgres_url)
        trials = study.get_trials(deepcopy=False)
        done = [t for t in trials if t.state == TrialState.COMPLETE]
        assert sorted(int(t.user_attrs[TrialAttr.CONFIG_INDEX]) for t in done) == list(range(8))
        assert all(t.state in (TrialState.COMPLETE, TrialState.FAIL) for t in trials)
        for trial in done:  # the same 4-D point in every phase
            assert trial.params == pytest.approx(design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])].params)
            workers.add(trial.user_attrs[TrialAttr.WORKER])
    assert len(workers) >= 2, workers
