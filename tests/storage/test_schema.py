"""The storage schema: study/trial attributes written through the helpers and read back typed, on both backends."""

from __future__ import annotations

import math
from pathlib import Path

import optuna
import pytest
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState

from gcrl_hpo.landscape.design import landscape_design
from gcrl_hpo.landscape.spec import spec_from_dict
from gcrl_hpo.storage import frames, schema
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import (
    BestTrial,
    CheckpointRef,
    DuplicateResultError,
    LandscapeNotFoundError,
    Lineage,
    SchemaError,
    StudyAttr,
    TrialAttr,
)
from gcrl_hpo.storage.trial_queue import claim_waiting_trials, release_trials

optuna.logging.set_verbosity(optuna.logging.WARNING)

SEEDS = [0, 1]
PHASE_STEPS = [100, 200]
# Per config: (success per seed, r_dist per seed, diverged per seed, diverged_at per seed)
RESULTS = {
    0: ([0.2, 0.4], [0.5, 0.6], [False, False], [None, None]),
    1: ([0.0, 0.0], [0.0, 0.1], [True, False], [40, -1]),  # -1: the checkpoint counters' "did not diverge"
    2: ([0.9, 0.7], [0.8, 0.7], [False, False], [None, None]),
}


@pytest.fixture
def spec():
    return spec_from_dict(
        {
            "name": "toy-land",
            "agent": "gciql",
            "dataset": "pointmaze-medium-navigate-v0",
            "seeds": len(SEEDS),
            "design": {"size": 4, "sobol_seed": 0},
            "phases": {"steps": PHASE_STEPS},
            "worker": {"members_per_worker": 4},
        }
    )


def _complete(storage, trial_id: int, config_index: int, phase: int) -> float:
    success, r_dist, diverged, diverged_at = RESULTS[config_index]
    schema.write_trial_attrs(
        storage,
        trial_id,
        success=success,
        r_dist=r_dist,
        diverged=diverged,
        diverged_at=diverged_at,
        steps=[PHASE_STEPS[phase - 1]] * 2,
        train_seconds=[10.0, 10.0],
        eval_seconds=[2.0, 2.5],
        checkpoints=[CheckpointRef(s, f"art-{phase}-{config_index}-{s}", f"sha-{s}") for s in SEEDS],
        diagnostics={"advantage_std": [0.1, 0.2]},
        worker="host:7",
    )
    value = schema.trial_value(success)
    storage.set_trial_state_values(trial_id, TrialState.COMPLETE, [value])
    return value


def _build_landscape(storage, spec) -> None:
    """Phase 1: 4 configurations enqueued, 3 complete (config 1 once released first), 1 waiting.
    Phase 2: started from phase 1's best, 1 configuration complete."""
    design = landscape_design(spec)
    distributions = schema.param_distributions(spec.to_dict()["search_space"])
    for phase in (1, 2):
        study = optuna.create_study(
            storage=storage, study_name=schema.study_name(spec.name, phase), direction="maximize"
        )
        attrs = dict(
            landscape=spec.name,
            phase=phase,
            num_phases=spec.num_phases,
            spec=spec.to_dict(),
            agent_config=spec.agent_config().to_dict(),
            design=[p.to_dict() for p in design],
            phase_steps=PHASE_STEPS,
            start_step=0 if phase == 1 else PHASE_STEPS[0],
            end_step=PHASE_STEPS[phase - 1],
            status="running",
        )
        if phase == 2:
            attrs["lineage"] = Lineage(1, 2, 2, tuple(CheckpointRef(s, f"art-1-2-{s}", f"sha-{s}") for s in SEEDS))
        schema.write_study_attrs(study, **attrs)
        for point in design:
            schema.enqueue_config(study, point.index, point.params, distributions, SEEDS)
        study_id = storage.get_study_id_from_name(study.study_name)
        if phase == 1:
            claimed = claim_waiting_trials(storage, study_id, 3)  # trials 0, 1, 2 = configs 0, 1, 2
            release_trials(storage, study_id, [claimed[1]])  # config 1 goes back as trial 4
            claimed = [claimed[0], claimed[2], *claim_waiting_trials(storage, study_id, 2)]  # + trials 3, 4
            for trial_id in claimed:
                config = storage.get_trial(trial_id).user_attrs["config_index"]
                if config in RESULTS:
                    _complete(storage, trial_id, config, phase)
                else:  # config 3: give it back, it stays WAITING
                    release_trials(storage, study_id, [trial_id])
            schema.write_study_attrs(study, best=BestTrial(2, 2, 0.8, 0.75), status="complete")
        else:
            (trial_id,) = claim_waiting_trials(storage, study_id, 1)
            _complete(storage, trial_id, 0, phase)
    optuna.create_study(storage=storage, study_name="someone-elses-study")


def test_study_names():
    assert schema.study_name("crl-cube", 3) == "crl-cube/phase-3"
    assert schema.parse_study_name("crl-cube/phase-3") == ("crl-cube", 3)
    for other in ("crl-cube", "crl-cube/phase-0", "crl-cube/phase-x", "a/b/phase-1", "no-studies-here"):
        assert schema.parse_study_name(other) is None
    with pytest.raises(SchemaError):
        schema.study_name("bad/name", 1)
    with pytest.raises(SchemaError):
        schema.study_name("ok", 0)


def test_the_spec_names_its_studies_as_the_schema_does(spec):
    assert spec.study_name(2) == schema.study_name(spec.name, 2)


def test_landscape_round_trip(storage_url, spec):
    storage = open_storage(storage_url)
    _build_landscape(storage, spec)

    assert schema.list_landscapes(storage) == ["toy-land"]
    record = schema.read_landscape(storage, "toy-land")
    assert [p.phase for p in record.phases] == [1, 2]
    assert record.spec == spec.to_dict() and spec_from_dict(record.spec) == spec
    assert record.num_phases == 2 and not record.complete
    first, second = record.phase(1), record.phase(2)
    assert first.study_name == "toy-land/phase-1" and first.schema_version == schema.SCHEMA_VERSION
    assert first.phase_steps == (100, 200) and (first.start_step, first.end_step) == (0, 100)
    assert first.complete and first.best == BestTrial(2, 2, 0.8, 0.75) and first.lineage is None
    assert first.design == [p.to_dict() for p in landscape_design(spec)]
    assert first.agent_config == spec.agent_config().to_dict()
    assert second.status == "running" and second.best is None
    assert second.lineage.from_phase == 1 and second.lineage.checkpoint(1).artifact_id == "art-1-2-1"
    with pytest.raises(LandscapeNotFoundError, match="toy-land"):
        schema.read_landscape(storage, "missing")
    with pytest.raises(LandscapeNotFoundError, match="no phase 3"):
        record.phase(3)

    study = optuna.load_study(study_name="toy-land/phase-1", storage=storage)
    completed = schema.completed_configs(study)
    assert sorted(completed) == [0, 1, 2]  # one per configuration; the released trial is FAIL history
    assert completed[1].number == 4
    assert schema.missing_configs(study, range(4)) == []  # config 3 waits
    states = [t.state for t in study.get_trials(deepcopy=False)]
    assert states.count(TrialState.FAIL) == 2 and states.count(TrialState.WAITING) == 1

    records = {c: schema.trial_record(t) for c, t in completed.items()}
    diverging = records[1]
    assert diverging.seeds == (0, 1) and diverging.diverged == (True, False)
    assert diverging.diverged_at == (40, None) and diverging.success == (0.0, 0.0) and diverging.value == 0.0
    assert diverging.released_from == 1 and diverging.state == "COMPLETE"
    assert records[2].checkpoint(1) == CheckpointRef(1, "art-1-2-1", "sha-1")
    assert records[2].diagnostics == {"advantage_std": (0.1, 0.2)}
    assert records[0].learning_rate == pytest.approx(landscape_design(spec)[0].learning_rate)

    table = frames.phase_table(storage, "toy-land")
    assert list(table[["phase", "config_index"]].itertuples(index=False, name=None)) == [(1, 0), (1, 1), (1, 2), (2, 0)]
    row = table.iloc[2]
    assert row.value == pytest.approx(0.8) and row.r_dist_mean == pytest.approx(0.75)
    assert row.success == (0.9, 0.7) and row.seeds == (0, 1) and row.diverged_fraction == 0.0
    assert row.study_name == "toy-land/phase-1" and row.end_step == 100 and row.worker == "host:7"
    assert table.iloc[1].diverged_fraction == 0.5
    assert table.iloc[3].end_step == 200 and table.iloc[3].steps == (200, 200)
    design = landscape_design(spec)
    assert table.learning_rate.tolist() == pytest.approx([design[k].learning_rate for k in (0, 1, 2, 0)])
    assert table.awr_temperature.tolist() == pytest.approx([design[k].awr_temperature for k in (0, 1, 2, 0)])
    assert frames.phase_table(storage, "toy-land", phases=[2]).config_index.tolist() == [0]

    members = frames.member_table(storage, "toy-land")
    assert len(members) == 8 and members.columns[6] == "seed"
    diverging_members = members[(members.phase == 1) & (members.config_index == 1)]
    assert diverging_members.diverged_at.iloc[0] == 40 and diverging_members.diverged_at.isna().iloc[1]
    assert diverging_members.diverged.tolist() == [True, False] and members.seed.tolist()[:2] == [0, 1]


def test_duplicate_results_are_reported(storage_url, spec):
    storage = open_storage(storage_url)
    study = optuna.create_study(storage=storage, study_name="dup/phase-1", direction="maximize")
    distributions = schema.param_distributions(spec.to_dict()["search_space"])
    point = landscape_design(spec)[0]
    for _ in range(2):
        schema.enqueue_config(study, 0, point.params, distributions, SEEDS)
    for trial_id in claim_waiting_trials(storage, storage.get_study_id_from_name("dup/phase-1"), 2):
        _complete(storage, trial_id, 0, 1)
    with pytest.raises(DuplicateResultError, match=r"config 0: trials \[0, 1\]"):
        schema.completed_configs(study)
    with pytest.warns(UserWarning, match="more than one COMPLETE"):
        assert schema.completed_configs(study, strict=False)[0].number == 0
    with pytest.raises(DuplicateResultError):
        frames.phase_table(storage, "dup")


def test_writers_refuse_what_the_schema_does_not_hold(tmp_path):
    storage = open_storage(str(tmp_path / "s.db"))
    study = optuna.create_study(storage=storage, study_name="w/phase-1")
    with pytest.raises(SchemaError, match="unknown study attribute"):
        schema.write_study_attrs(study, phase_step=[1])
    with pytest.raises(SchemaError, match="status"):
        schema.write_study_attrs(study, status="done")
    with pytest.raises(SchemaError, match="strictly increasing"):
        schema.write_study_attrs(study, phase_steps=[2, 1])
    with pytest.raises(SchemaError, match="lineage"):
        schema.write_study_attrs(study, lineage={"from_phase": 1})
    assert study.user_attrs == {}  # nothing written by a refused call

    schema.enqueue_config(
        study,
        0,
        {"learning_rate": 1e-4, "awr_temperature": 1.0},
        schema.param_distributions(
            {
                "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
                "awr_temperature": {"low": 0.0, "high": 30.0, "log": False},
            }
        ),
        [0, 1, 2],
    )
    (trial_id,) = claim_waiting_trials(storage, storage.get_study_id_from_name("w/phase-1"), 1)
    with pytest.raises(SchemaError, match="2 values for 3 seeds"):
        schema.write_trial_attrs(storage, trial_id, success=[0.1, 0.2])
    with pytest.raises(SchemaError, match="unknown trial attribute"):
        schema.write_trial_attrs(storage, trial_id, sucess=[0.1, 0.2, 0.3])
    schema.write_trial_attrs(storage, trial_id, success=[0.1, 0.2, 0.3])
    storage.set_trial_state_values(trial_id, TrialState.COMPLETE, [0.2])
    with pytest.raises(SchemaError, match=r"lacks the user attribute\(s\) \['r_dist'"):
        schema.trial_record(storage.get_trial(trial_id))
    with pytest.raises(SchemaError, match="outside|isn't contained"):
        schema.enqueue_config(
            study,
            1,
            {"learning_rate": 1.0, "awr_temperature": 1.0},
            schema.param_distributions(
                {
                    "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
                    "awr_temperature": {"low": 0.0, "high": 30.0},
                }
            ),
            [0],
        )


def test_newer_schema_is_refused(tmp_path):
    storage = open_storage(str(tmp_path / "s.db"))
    study = optuna.create_study(storage=storage, study_name="future/phase-1")
    study.set_user_attr(StudyAttr.SCHEMA_VERSION, schema.SCHEMA_VERSION + 1)
    with pytest.raises(SchemaError, match="upgrade gcrl-hpo"):
        schema.read_landscape(storage, "future")


def test_keys_are_documented():
    doc = (Path(schema.__file__).parents[1] / "SCHEMA.md").read_text(encoding="utf-8")  # storage/SCHEMA.md
    for key in (*schema.STUDY_ATTRS, *schema.TRIAL_ATTRS, *schema.PARAM_NAMES):
        assert f"`{key}`" in doc, key
    assert TrialAttr.CONFIG_INDEX in schema.CONFIG_ATTRS and not math.isnan(schema.trial_value([0.5, 1.0]))


# ---------------------------------------------------------------------------------------------------------------------
# Landscapes in d dimensions.

SPACE_3D = {
    "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
    "awr_temperature": {"low": 0.0, "high": 30.0, "log": False},
    "batch_size": {"low": 256, "high": 1024, "log": False, "type": "int", "step": 256},
    "sampling.value_p_randomgoal": {"low": 0.0, "high": 0.6, "log": False},
}


def test_param_distributions_of_every_axis():
    dists = schema.param_distributions(SPACE_3D)
    assert list(dists) == ["learning_rate", "awr_temperature", "batch_size", "sampling.value_p_randomgoal"]
    assert dists["batch_size"] == IntDistribution(256, 1024, step=256)
    assert dists["sampling.value_p_randomgoal"] == FloatDistribution(0.0, 0.6)
    assert schema.param_distributions({**SPACE_3D, "latent_dim": {"low": 8, "high": 64, "log": True, "type": "int"}})[
        "latent_dim"
    ] == IntDistribution(8, 64, log=True)
    old = {k: SPACE_3D[k] for k in schema.PARAM_NAMES}  # a 2-D landscape's stored dict: as before
    assert schema.param_distributions(old) == {
        "learning_rate": FloatDistribution(1e-6, 1e-2, log=True),
        "awr_temperature": FloatDistribution(0.0, 30.0),
    }
    with pytest.raises(SchemaError, match="search_space.awr_temperature: missing"):
        schema.param_distributions({"learning_rate": SPACE_3D["learning_rate"]})
    with pytest.raises(SchemaError, match="search_space.batch_size"):
        schema.param_distributions({**SPACE_3D, "batch_size": {"low": 256.5, "high": 1024, "type": "int"}})
    with pytest.raises(SchemaError, match="search_space.tau"):
        schema.param_distributions({**SPACE_3D, "tau": {"low": 0.1}})


def test_a_three_dimensional_configuration_is_enqueued_claimed_released_and_read(tmp_path):
    storage = open_storage(str(tmp_path / "s.db"))
    study = optuna.create_study(storage=storage, study_name="d3/phase-1", direction="maximize")
    study_id = storage.get_study_id_from_name("d3/phase-1")
    dists = schema.param_distributions(SPACE_3D)
    params = {"learning_rate": 1e-4, "awr_temperature": 3.0, "batch_size": 512, "sampling.value_p_randomgoal": 0.25}
    schema.enqueue_config(study, 0, params, dists, SEEDS)
    schema.enqueue_config(study, 1, {**params, "batch_size": 768.0}, dists, SEEDS)  # an integral float is an int
    waiting = schema.trial_record(study.get_trials()[0])
    assert waiting.params == params and (waiting.learning_rate, waiting.awr_temperature) == (1e-4, 3.0)
    assert isinstance(waiting.params["batch_size"], int) and list(waiting.params) == list(params)
    (first,) = claim_waiting_trials(storage, study_id, 1)
    release_trials(storage, study_id, [first])  # the copy carries every param and distribution
    copy = next(t for t in storage.get_all_trials(study_id) if t.state == TrialState.WAITING and t.number == 2)
    assert copy.params == params and copy.distributions == dists
    bad = [
        ({k: v for k, v in params.items() if k != "batch_size"}, dists, "same axes"),
        (params, {k: v for k, v in dists.items() if k != "batch_size"}, "same axes"),
        (
            {k: v for k, v in params.items() if k != "awr_temperature"},
            {k: v for k, v in dists.items() if k != "awr_temperature"},
            "awr_temperature",
        ),
        ({**params, "batch_size": 600.5}, dists, "batch_size=600.5 must be an integer"),
        ({**params, "batch_size": 600}, dists, "configuration 3"),  # not on the step grid
    ]
    for p, d, message in bad:
        with pytest.raises(SchemaError, match=message):
            schema.enqueue_config(study, 3, p, d, SEEDS)


def test_a_d_dimensional_landscapes_tables_have_a_column_per_axis(tmp_path):
    spec = spec_from_dict(
        {
            "name": "d3",
            "agent": "gciql",
            "dataset": "pointmaze-medium-navigate-v0",
            "seeds": len(SEEDS),
            "design": {"size": 4, "sobol_seed": 0},
            "phases": {"steps": [100]},
            "worker": {"members_per_worker": 4},
            "search_space": {
                "sampling": {"value_p_randomgoal": {"low": 0.0, "high": 0.6}},
                "batch_size": {"low": 256, "high": 1024, "step": 256, "type": "int"},
            },
        }
    )
    storage = open_storage(str(tmp_path / "s.db"))
    study = optuna.create_study(storage=storage, study_name="d3/phase-1", direction="maximize")
    design = landscape_design(spec)
    schema.write_study_attrs(study, landscape="d3", phase=1, spec=spec.to_dict(), design=[p.to_dict() for p in design])
    dists = schema.param_distributions(spec.to_dict()["search_space"])
    assert dists == spec.search_space.distributions()
    for point in design:
        schema.enqueue_config(study, point.index, point.params, dists, SEEDS)
    for trial_id in claim_waiting_trials(storage, storage.get_study_id_from_name("d3/phase-1"), 2):
        _complete(storage, trial_id, storage.get_trial(trial_id).user_attrs["config_index"], 1)
    table = frames.phase_table(storage, "d3")
    names = ["learning_rate", "awr_temperature", "batch_size", "sampling.value_p_randomgoal"]
    assert list(table.columns[7:12]) == [*names, "value"]
    for _, row in table.iterrows():
        assert [row[n] for n in names] == list(design[row.config_index].params.values())
    members = frames.member_table(storage, "d3")
    assert list(members.columns[4:9]) == [*names, "seed"] and len(members) == 4
    assert members["batch_size"].tolist() == [design[k].values["batch_size"] for k in (0, 0, 1, 1)]
