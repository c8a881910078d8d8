"""Pinned axes (``low == high``): the spec rules, the design over the swept axes only, single-value Optuna
distributions through the storage schema and the tuning samplers, and a landscape sweeping only the expectile trained
and analysed end to end."""

from __future__ import annotations

import copy
import json
import math
import warnings
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState
from scipy.stats import qmc

from gcrl_hpo.landscape.design import (
    DesignPoint,
    design_from_dicts,
    landscape_design,
    map_unit,
    sobol_design,
)
from gcrl_hpo.landscape.spec import Dimension, SearchSpace, SpecError, TuningSpec, load_spec, spec_from_dict
from gcrl_hpo.orchestration.manager import advance, landscape_complete
from gcrl_hpo.orchestration.phase_job import phase_members, point_config
from gcrl_hpo.orchestration.tuning import make_sampler, tune
from gcrl_hpo.orchestration.worker import WorkerContext, work_once
from gcrl_hpo.storage.artifacts import open_artifact_store
from gcrl_hpo.storage.rdb import open_storage
from gcrl_hpo.storage.schema import TrialAttr, enqueue_config, param_distributions, trial_record

NAME = "pointmaze-medium-navigate-v0"
MINIMAL = {"name": "pin", "agent": "gcivl", "dataset": NAME, "phases": {"steps": [100]}}
ETA = 3e-4
#: η and α pinned, only the expectile swept.
ONLY_EXPECTILE = {
    "learning_rate": {"low": ETA, "high": ETA, "log": True},
    "awr_temperature": {"low": 10.0, "high": 10.0},
    "expectile": {"low": 0.6, "high": 0.95},
}


def with_space(space: dict, base: dict | None = None) -> dict:
    data = copy.deepcopy(MINIMAL if base is None else base)
    data["search_space"] = copy.deepcopy(space)
    return data


def eta_of(u: float, low: float = 1e-6, high: float = 1e-2) -> float:
    """The paper's log map, transcribed: 10^(log10 a + u (log10 b − log10 a))."""
    return 10.0 ** (math.log10(low) + u * (math.log10(high) - math.log10(low)))


# ---------------------------------------------------------------------------------------------------------------------
# Spec


def test_a_pinned_axis_is_stored_in_the_same_form_and_reads_back():
    spec = spec_from_dict(with_space({"awr_temperature": {"low": 10.0, "high": 10.0}}))
    space = spec.search_space
    assert space.awr_temperature == Dimension(10.0, 10.0) and space.awr_temperature.pinned
    assert not space.learning_rate.pinned
    assert space.names == ("learning_rate", "awr_temperature")  # the trials still carry α
    assert (space.swept_names, space.pinned_names, space.ndim) == (("learning_rate",), ("awr_temperature",), 1)
    stored = spec.to_dict()["search_space"]
    assert stored == {
        "learning_rate": {"low": 1e-6, "high": 1e-2, "log": True},
        "awr_temperature": {"low": 10.0, "high": 10.0, "log": False},  # no new keys
    }
    back = spec_from_dict(json.loads(json.dumps(spec.to_dict())))
    assert back == spec and back.to_dict() == spec.to_dict()
    # An unpinned (η, α) spec: the dict stored before pinned axes existed, byte for byte.
    plain = spec_from_dict(MINIMAL).to_dict()["search_space"]
    assert json.dumps(plain) == (
        '{"learning_rate": {"low": 1e-06, "high": 0.01, "log": true}, '
        '"awr_temperature": {"low": 0.0, "high": 30.0, "log": false}}'
    )


def test_a_toml_file_pins_eta_and_alpha_and_sweeps_the_expectile(tmp_path):
    path = tmp_path / "pinned.toml"
    path.write_text(
        'name = "pinned"\nagent = "gcivl"\ndataset = "pointmaze-medium-navigate-v0"\n[phases]\nsteps = [1000]\n'
        "[search_space.learning_rate]\nlow = 3e-4\nhigh = 3e-4\nlog = true\n"
        "[search_space.awr_temperature]\nlow = 10.0\nhigh = 10.0\n"
        "[search_space.expectile]\nlow = 0.6\nhigh = 0.95\n"
    )
    space = load_spec(path).search_space
    assert space.swept_names == ("expectile",) and space.pinned_names == ("learning_rate", "awr_temperature")
    assert space.dimension("learning_rate").to_dict() == {"low": 3e-4, "high": 3e-4, "log": True}


def test_pinned_dimensions_follow_the_rules_of_their_kind():
    assert Dimension(256, 256, type="int").pinned and Dimension(256, 256, type="int").to_dict() == {
        "low": 256,
        "high": 256,
        "log": False,
        "type": "int",
    }
    assert Dimension(64, 64, type="int", step=64).to_dict()["step"] == 64  # (high − low) % step = 0
    assert Dimension(8, 8, log=True, type="int").pinned
    bad = [
        (dict(low=0.0, high=0.0, log=True), "low", "> 0 on a log scale"),
        (dict(low=-1e-3, high=-1e-3, log=True), "low", "> 0 on a log scale"),
        (dict(low=0, high=0, log=True, type="int"), "low", "≥ 1 on an integer log scale"),
        (dict(low=256.5, high=256.5, type="int"), "low", "must be an integer"),
        (dict(low=256, high=256.0, type="int"), "high", "must be an integer"),
        (dict(low=0.5, high=0.4), "low", "must be < high = 0.4 (or equal to it, which pins the axis"),
        (dict(low=math.inf, high=math.inf), "low", "finite number"),
    ]
    for kwargs, field, allowed in bad:
        with pytest.raises(SpecError) as info:
            Dimension(**kwargs)
        assert info.value.field == field and allowed in str(info.value), kwargs


def test_every_axis_pinned_is_refused_naming_the_fix():
    space = {"learning_rate": {"low": ETA, "high": ETA, "log": True}, "awr_temperature": {"low": 1.0, "high": 1.0}}
    for data in (with_space(space), with_space({**space, "expectile": {"low": 0.7, "high": 0.7}})):
        with pytest.raises(SpecError) as info:
            spec_from_dict(data)
        assert info.value.field == "search_space"
        assert "every axis is pinned" in str(info.value) and "give one axis low < high" in str(info.value)
    with pytest.raises(SpecError, match="every axis is pinned"):
        SearchSpace(learning_rate=Dimension(ETA, ETA, log=True), awr_temperature=Dimension(1.0, 1.0))


EXTRAS = ("batch_size", "w_max", "discount", "tau", "expectile", "dual_margin", "sampling.value_p_curgoal")


def _extras(n: int, pinned: tuple[str, ...] = ()) -> dict:
    ranges = {
        "batch_size": {"low": 64, "high": 256, "type": "int"},
        "w_max": {"low": 10.0, "high": 100.0},
        "discount": {"low": 0.9, "high": 0.99},
        "tau": {"low": 0.001, "high": 0.01},
        "expectile": {"low": 0.6, "high": 0.9},
        "dual_margin": {"low": 0.01, "high": 0.1},
        "sampling.value_p_curgoal": {"low": 0.0, "high": 0.5},
    }
    space: dict = {}
    for name in EXTRAS[:n]:
        dim = dict(ranges[name])
        if name in pinned:
            dim["high"] = dim["low"]
        *tables, key = name.split(".")
        node = space
        for t in tables:
            node = node.setdefault(t, {})
        node[key] = dim
    return space


def test_at_most_eight_swept_axes_pinned_ones_not_counted():
    nine = with_space(_extras(7))  # η, α + 7 swept
    with pytest.raises(SpecError) as info:
        spec_from_dict(nine)
    assert info.value.field == "search_space" and "at most 8 swept axes" in str(info.value)
    eight = spec_from_dict(with_space(_extras(7, pinned=("w_max",))))  # 9 axes, 8 swept
    assert eight.search_space.ndim == 8 and eight.search_space.pinned_names == ("w_max",)
    with pytest.raises(SpecError, match=r"10 axes \(9 swept, 1 pinned\)"):
        spec_from_dict(with_space({**_extras(7), "actor_width": {"low": 8, "high": 8, "type": "int"}}))


def test_a_pinned_shape_axis_may_span_phases_a_swept_one_may_not():
    two_phases = {**MINIMAL, "phases": {"steps": [100, 200]}}
    spec = spec_from_dict(with_space({"value_width": {"low": 16, "high": 16, "type": "int"}}, two_phases))
    assert spec.search_space.pinned_names == ("value_width",)
    with pytest.raises(SpecError, match="changes parameter shapes"):
        spec_from_dict(with_space({"value_width": {"low": 16, "high": 32, "type": "int"}}, two_phases))
    # A pinned extra axis is still checked against the agent and [agent_config].
    with pytest.raises(SpecError, match="gives an invalid gcivl configuration"):
        spec_from_dict(with_space({"expectile": {"low": 1.5, "high": 1.5}}))
    with pytest.raises(SpecError, match="also set in"):
        spec_from_dict({**with_space({"tau": {"low": 0.01, "high": 0.01}}), "agent_config": {"tau": 0.01}})


# ---------------------------------------------------------------------------------------------------------------------
# Design


def test_the_design_is_the_sobol_design_over_the_swept_axes_only():
    space = SearchSpace(awr_temperature=Dimension(10.0, 10.0), extra={"expectile": Dimension(0.6, 0.95)})
    design = sobol_design(16, 3, space)
    units = qmc.Sobol(d=2, scramble=True, seed=3).random_base2(4)  # (η, expectile): α is no coordinate
    for point, (u_eta, u_exp) in zip(design, units, strict=True):
        assert point.unit == (u_eta, u_exp)
        assert point.values == {
            "learning_rate": pytest.approx(eta_of(u_eta), rel=1e-12),
            "awr_temperature": 10.0,
            "expectile": pytest.approx(0.6 + u_exp * 0.35, rel=1e-12),
        }
        assert list(point.values) == ["learning_rate", "awr_temperature", "expectile"]
        assert type(point.values["awr_temperature"]) is float and point.values["awr_temperature"] == 10.0
    # Pinning α and adding the expectile moves no η: the (η, α) design's first coordinate, point for point.
    plane = sobol_design(16, 3, SearchSpace())
    assert [p.unit for p in plane] == [p.unit for p in design]
    assert [p.learning_rate for p in plane] == [p.learning_rate for p in design]


def test_a_single_swept_axis_is_a_one_dimensional_sobol_design():
    spec = spec_from_dict(with_space(ONLY_EXPECTILE))
    design = landscape_design(spec)  # 64 points by default
    units = qmc.Sobol(d=1, scramble=True, seed=0).random_base2(6)[:, 0]
    assert [p.unit for p in design] == [(u,) for u in units]
    assert [p.values["expectile"] for p in design] == pytest.approx(0.6 + units * 0.35, rel=1e-12)
    assert {p.learning_rate for p in design} == {ETA} and {p.awr_temperature for p in design} == {10.0}
    # Each of the 64 intervals of width 1/64 holds one point (the net property in one dimension).
    assert sorted(np.floor(units * 64).astype(int)) == list(range(64))


def test_a_pinned_value_is_exact_on_every_scale():
    for dim, value in (
        (Dimension(ETA, ETA, log=True), ETA),
        (Dimension(0.7, 0.7), 0.7),
        (Dimension(256, 256, type="int"), 256),
        (Dimension(8, 8, log=True, type="int"), 8),
    ):
        for u in (0.0, 0.3, 0.999999):
            x = map_unit(u, dim)
            assert x == value and type(x) is type(value)
    space = SearchSpace(extra={"batch_size": Dimension(128, 128, type="int"), "expectile": Dimension(0.6, 0.9)})
    design = sobol_design(8, 1, space)
    assert {p.values["batch_size"] for p in design} == {128} and all(len(p.unit) == 3 for p in design)


def test_stored_records_with_pinned_axes_read_back():
    spec = spec_from_dict(with_space(ONLY_EXPECTILE))
    design = landscape_design(spec)
    records = json.loads(json.dumps([p.to_dict() for p in design]))
    assert records[0] == {"index": 0, "unit": [design[0].unit[0]], **design[0].values}
    assert design_from_dicts(records) == design
    assert [p.values for p in design_from_dicts(records)] == [p.values for p in design]
    with pytest.raises(ValueError, match="0 unit coordinates for 3 axes"):
        DesignPoint.from_dict({**records[0], "unit": []})
    with pytest.raises(ValueError, match="4 unit coordinates for 3 axes"):
        DesignPoint.from_dict({**records[0], "unit": [0.1] * 4})


# ---------------------------------------------------------------------------------------------------------------------
# Optuna: single-value distributions through the schema and the samplers


def test_single_value_distributions_round_trip_through_the_storage_schema(tmp_path):
    data = with_space({**ONLY_EXPECTILE, "batch_size": {"low": 128, "high": 128, "type": "int"}})
    spec = spec_from_dict(data)
    distributions = param_distributions(spec.to_dict()["search_space"])
    assert distributions == spec.search_space.distributions()
    assert distributions["learning_rate"] == FloatDistribution(ETA, ETA, log=True)
    assert distributions["awr_temperature"] == FloatDistribution(10.0, 10.0)
    assert distributions["batch_size"] == IntDistribution(128, 128)
    assert all(distributions[n].single() for n in spec.search_space.pinned_names)
    assert not distributions["expectile"].single()
    storage = open_storage(f"sqlite:///{tmp_path / 'db.sqlite'}")
    study = optuna.create_study(storage=storage, study_name="pin/phase-1", direction="maximize")
    design = sobol_design(4, 0, spec.search_space)
    for point in design:
        enqueue_config(study, point.index, point.params, distributions, [0, 1])
    trials = optuna.load_study(study_name="pin/phase-1", storage=storage).get_trials()
    assert [t.state for t in trials] == [TrialState.WAITING] * 4
    for trial, point in zip(trials, design, strict=True):
        assert trial.params == point.params and trial.distributions == distributions
        record = trial_record(trial)
        assert record.params == point.params and type(record.params["batch_size"]) is int
        assert (record.learning_rate, record.awr_temperature) == (ETA, 10.0)


@pytest.mark.parametrize("sampler", ["tpe", "gp", "cmaes", "random", "sobol"])
def test_every_tuning_sampler_varies_only_the_swept_axis(sampler):
    spec = spec_from_dict(with_space(ONLY_EXPECTILE))
    distributions = spec.search_space.distributions()
    study = optuna.create_study(direction="maximize", sampler=make_sampler(TuningSpec(sampler=sampler), 7))
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(12):
            trial = study.ask(fixed_distributions=distributions)
            study.tell(trial, -((trial.params["expectile"] - 0.8) ** 2))
    params = [t.params for t in study.trials]
    assert all(p["learning_rate"] == ETA and p["awr_temperature"] == 10.0 for p in params)
    expectiles = [p["expectile"] for p in params]
    assert len(set(expectiles)) == 12 and all(0.6 <= e <= 0.95 for e in expectiles)
    assert all(t.distributions == distributions for t in study.trials)


# ---------------------------------------------------------------------------------------------------------------------
# End to end: a landscape and a tuning study sweeping only the expectile


def tiny(dataset_dir: Path, name: str, **extra) -> dict:
    return {
        "name": name,
        "agent": "gcivl",
        "dataset": NAME,
        "dataset_dir": str(dataset_dir),
        "seeds": 2,
        "design": {"size": 4},
        "phases": {"steps": [10]},
        "evaluation": {"episodes_per_task": 1, "max_episode_steps": 20},
        "agent_config": {"actor_hidden": [8, 8], "value_hidden": [8, 8], "batch_size": 16},
        "diagnostics": {"batches": 1, "batch_size": 16},
        "worker": {"members_per_worker": 8},
        "search_space": copy.deepcopy(ONLY_EXPECTILE),
        **extra,
    }


def test_a_landscape_sweeping_only_the_expectile_trains_and_is_analysed(tmp_path, dataset_dir):
    from gcrl_hpo.analysis.landscape_figures import landscape_figure
    from gcrl_hpo.analysis.report import write_report
    from gcrl_hpo.analysis.tables import analyze
    from gcrl_hpo.cli.analysis import _slice_axes
    from gcrl_hpo.errors import GcrlHpoError

    spec = spec_from_dict(tiny(dataset_dir, "only-expectile"))
    design = landscape_design(spec)
    units = qmc.Sobol(d=1, scramble=True, seed=0).random_base2(2)[:, 0]
    assert [p.values["expectile"] for p in design] == pytest.approx(0.6 + 0.35 * units, rel=1e-12)
    assert all(point_config(spec, p).learning_rate == ETA for p in design)
    members = phase_members(spec, 1, design)
    assert {(m.learning_rate, m.awr_temperature) for m in members} == {(ETA, 10.0)}
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    storage, store = open_storage(url), open_artifact_store(str(tmp_path / "artifacts"))
    ctx = WorkerContext(storage, store)
    try:
        advance(storage, spec, store)
        while not landscape_complete(storage, spec.name):
            work_once(ctx, spec.name, lambda event: None)
            advance(storage, spec, store)
    finally:
        ctx.close()
    study = optuna.load_study(study_name=spec.study_name(1), storage=url)
    trials = study.get_trials(deepcopy=False)
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 4
    for trial in trials:
        point = design[int(trial.user_attrs[TrialAttr.CONFIG_INDEX])]
        assert trial.params == point.params and trial.params["learning_rate"] == ETA
        assert trial.distributions["awr_temperature"] == FloatDistribution(10.0, 10.0)

    analysis = analyze(storage, [spec.name], artifact_store=store)
    (land,) = analysis.landscapes
    assert land.axis_names == ("expectile",) and [a.name for a in land.pinned_axes] == list(
        spec.search_space.pinned_names
    )
    final = analysis.tables["final_landscape"]
    assert "Best config (expectile)" in final.display.columns
    assert final.frame["best_awr_temperature"].tolist() == [10.0]
    assert "only-expectile: η pinned at 0.0003, α pinned at 10" in final.caption
    sampled = analysis.tables["sampled_space"]
    assert {"r2_expectile", "r2_main", "r2_full", "pd_range_expectile"} <= set(sampled.frame.columns)
    assert not {"r2_eta", "r2_alpha", "pd_range_eta"} & set(sampled.frame.columns)
    result = landscape_figure(land, grid=8)
    assert result.figure is not None and result.caption.startswith("One swept axis, expectile")
    with pytest.raises(GcrlHpoError, match=r"'learning_rate' is pinned .*its swept axes are expectile"):
        landscape_figure(land, axes=("learning_rate", "expectile"))
    with pytest.raises(GcrlHpoError, match="their axes are expectile"):
        _slice_axes("learning_rate,expectile", analysis)
    report = write_report(analysis, tmp_path / "report", formats=("png",), artifact_store=store)
    assert (tmp_path / "report" / "figures" / "landscape_only-expectile.png").exists(), report.missing
    assert "One swept axis, expectile" in (tmp_path / "report" / "index.md").read_text()


def test_a_tuning_study_over_one_swept_axis_proposes_only_that_axis(tmp_path, dataset_dir):
    tuning = {"sampler": "tpe", "trials": 4, "promotion": "halving", "reduction": 2}
    spec = spec_from_dict(tiny(dataset_dir, "tune-expectile", tuning=tuning, phases={"steps": [10, 20]}))
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    tune(spec, url, str(tmp_path / "artifacts"))
    first = optuna.load_study(study_name=spec.study_name(1), storage=url).get_trials(deepcopy=False)
    done = [t for t in first if t.state == TrialState.COMPLETE]
    assert len(done) == 4
    assert {(t.params["learning_rate"], t.params["awr_temperature"]) for t in done} == {(ETA, 10.0)}
    assert len({t.params["expectile"] for t in done}) == 4
    second = optuna.load_study(study_name=spec.study_name(2), storage=url).get_trials(deepcopy=False)
    promoted = {t.params["expectile"] for t in second if t.state == TrialState.COMPLETE}
    assert len(promoted) == 2 and promoted <= {t.params["expectile"] for t in done}
