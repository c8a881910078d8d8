"""HIQL and GCBC landscapes end to end on a real storage: the phases complete, HIQL's diagnostics are computed from
V(s, φ([s; g])), GCBC's α is pinned and its diagnostics are n/a in the analysis."""

from __future__ import annotations

import math

import optuna
from factories import tiny_spec_dict
from optuna.trial import TrialState

from gcrl_hpo.analysis.tables import NOT_APPLICABLE, analyze
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.orchestration.manager import landscape_complete
from gcrl_hpo.orchestration.runner import run_landscape
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr


def diag(trial, name: str) -> list:
    """The per-seed values of diagnostic ``name`` a trial stores (``None`` for NaN)."""
    return list(trial.user_attrs[TrialAttr.DIAGNOSTICS][name])


def _run(tmp_path, dataset_dir, agent: str, **changes):
    data = tiny_spec_dict(dataset_dir, f"tiny-{agent}", size=4, steps=(10, 20), members=4, seeds=2)
    data.update(agent=agent, **changes)
    spec = spec_from_dict(data)
    url = f"sqlite:///{tmp_path / 'gcrl_hpo.db'}"
    run_landscape(spec, url, str(tmp_path / "artifacts"), workers=1)
    storage = open_storage(url)
    assert landscape_complete(storage, spec.name)
    trials = [
        t
        for phase in (1, 2)
        for t in optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials()
    ]
    assert len(trials) == 8 and all(t.state == TrialState.COMPLETE for t in trials)
    return spec, storage, trials


def test_a_hiql_landscape_with_a_high_level_temperature_axis_trains_and_diagnoses(tmp_path, dataset_dir):
    config = {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16, "subgoal_steps": 5, "rep_dim": 4}
    space = {"high_alpha": {"low": 0.0, "high": 10.0}}  # the high level's own temperature, a third axis
    spec, storage, trials = _run(tmp_path, dataset_dir, "hiql", agent_config=config, search_space=space)
    assert spec.agent_config().expectile == 0.7 and spec.agent_config().subgoal_steps == 5
    assert len({t.params["high_alpha"] for t in trials}) == 4  # each configuration its own α_h
    for trial in trials:
        assert all(math.isfinite(v) for v in diag(trial, "fr_auc") + diag(trial, "mrr"))
        assert all(math.isfinite(v) for v in diag(trial, "ess"))
        levels = [v for name in ("low_ess", "high_ess", "low_top5", "high_saturation") for v in diag(trial, name)]
        assert len(levels) == 8 and all(math.isfinite(v) for v in levels)
    table = analyze(storage, [spec.name], tables=["2"]).tables["compact_diagnostics"]
    (row,) = table.display.to_dict("records")
    assert row["Algorithm"] == "HIQL" and NOT_APPLICABLE not in row.values()


def test_a_gcbc_landscape_pins_alpha_and_has_no_diagnostics(tmp_path, dataset_dir):
    spec, storage, trials = _run(tmp_path, dataset_dir, "gcbc")
    assert spec.search_space.swept_names == ("learning_rate",)
    for trial in trials:
        assert trial.params["awr_temperature"] == 0.0
        assert all(v is None or math.isnan(v) for v in diag(trial, "fr_auc") + diag(trial, "ess"))
        assert all(0.0 <= v <= 1.0 for v in trial.user_attrs["success"])
    table = analyze(storage, [spec.name], tables=["2"]).tables["compact_diagnostics"]
    (row,) = table.display.to_dict("records")
    assert row["Algorithm"] == "GCBC" and row["FR-AUC"] == NOT_APPLICABLE and row["ESS"] == NOT_APPLICABLE
