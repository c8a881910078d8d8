"""Numerics revisions: a landscape stored by code that computed its trials differently is refused, not mixed."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from gcrl_hpo.landscape.numerics import CHANGES, NUMERICS, NumericsError
from gcrl_hpo.landscape.spec import SpecError, spec_from_dict
from gcrl_hpo.orchestration.manager import advance
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import StudyAttr

NAME = "pointmaze-medium-navigate-v0"


def make_spec(dataset_dir: Path, agent: str, precision: str):
    """A tiny landscape on the shared read-only pointmaze data (``dataset_dir`` of tests/conftest.py)."""
    return spec_from_dict(
        {
            "name": f"{agent}-{precision}",
            "agent": agent,
            "dataset": NAME,
            "dataset_dir": str(dataset_dir),
            "seeds": 1,
            "precision": precision,
            "design": {"size": 2},
            "phases": {"steps": [2]},
            "evaluation": {"episodes_per_task": 1, "max_episode_steps": 5},
            "agent_config": {"actor_hidden": [8], "value_hidden": [8], "batch_size": 8},
            "diagnostics": {"batches": 1, "batch_size": 8, "negatives": 3},
        }
    )


def store_as_revision(storage, spec, revision: int | None) -> dict:
    """Rewrite phase 1's stored spec as code of ``revision`` wrote it (``None``: before the field existed)."""
    study = optuna.load_study(study_name=spec.study_name(1), storage=storage)
    stored = dict(study.user_attrs[StudyAttr.SPEC])
    stored.pop("numerics")
    if revision is not None:
        stored["numerics"] = revision
    study.set_user_attr(StudyAttr.SPEC, stored)
    return stored


def states(storage, spec) -> list[TrialState]:
    return [t.state for t in optuna.load_study(study_name=spec.study_name(1), storage=storage).get_trials()]


def test_a_new_landscape_stores_this_codes_revision(tmp_path, dataset_dir):
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    spec = make_spec(dataset_dir, "gciql", "bfloat16")
    advance(storage, spec)
    stored = optuna.load_study(study_name=spec.study_name(1), storage=storage).user_attrs[StudyAttr.SPEC]
    assert stored["numerics"] == NUMERICS == CHANGES[-1].revision >= 2
    advance(storage, spec)  # the same code resumes it
    assert spec_from_dict(stored) == spec  # a record, not part of the spec


def test_a_bfloat16_gciql_landscape_of_revision_1_is_refused_everywhere_and_left_untouched(tmp_path, dataset_dir):
    url, artifacts = f"sqlite:///{tmp_path / 'db.sqlite'}", f"file://{tmp_path / 'artifacts'}"
    storage = open_storage(url)
    spec = make_spec(dataset_dir, "gciql", "bfloat16")
    advance(storage, spec)
    stored = store_as_revision(storage, spec, None)  # created before 2026-12-18: a float32 critic
    before = states(storage, spec)
    assert before == [TrialState.WAITING] * 2

    for attempt in (
        lambda: advance(storage, spec),
        lambda: run_landscape(spec, url, artifacts, workers=1),
        lambda: work_once(WorkerContext(storage, open_artifact_store(artifacts)), spec.name),
    ):
        with pytest.raises(NumericsError) as err:
            attempt()
        message = str(err.value)
        assert "'gciql-bfloat16'" in message and "numerics revision 1" in message
        assert "critic Q" in message and "commit 88c7386" in message and "another name" in message
    assert states(storage, spec) == before  # nothing claimed, trained or queued
    study = optuna.load_study(study_name=spec.study_name(1), storage=storage)
    assert study.user_attrs[StudyAttr.SPEC] == stored and len(optuna.get_all_study_summaries(storage)) == 1


@pytest.mark.parametrize(("agent", "precision"), [("gciql", "float32"), ("gcivl", "bfloat16")])
def test_landscapes_no_change_touches_resume_across_revisions(agent, precision, tmp_path, dataset_dir):
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    spec = make_spec(dataset_dir, agent, precision)
    advance(storage, spec)
    stored = store_as_revision(storage, spec, None)
    advance(storage, spec)
    assert WorkerContext(storage, None).spec(stored) == spec


def test_a_landscape_from_newer_code_and_a_bad_revision_are_refused(tmp_path, dataset_dir):
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    spec = make_spec(dataset_dir, "gcivl", "float32")
    advance(storage, spec)
    stored = store_as_revision(storage, spec, NUMERICS + 1)
    with pytest.raises(NumericsError, match=rf"newer gcrl-hpo \(numerics revision {NUMERICS + 1}; .*upgrade"):
        advance(storage, spec)
    with pytest.raises(NumericsError, match="upgrade"):
        WorkerContext(storage, None).spec(stored)
    for bad in (0, "2", 1.5, True):
        with pytest.raises(SpecError, match="numerics"):
            spec_from_dict({**spec.to_dict(), "numerics": bad})
