"""Landscape specs: defaults, round trips, every bad field named with what is allowed, and the shipped study files."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from gcrl_hpo.agents.registry import AGENTS, agent_class
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.phases import PAPER_PHASE_STEPS, paper_eval_steps
from gcrl_hpo.landscape.spec import (
    Dimension,
    LandscapeSpec,
    PhaseSpec,
    SearchSpace,
    SpecError,
    load_spec,
    spec_from_dict,
)

STUDIES = Path(__file__).resolve().parents[2] / "studies"

MINIMAL: dict[str, Any] = {
    "name": "demo",
    "agent": "gciql",
    "dataset": "cube-single-play-v0",
    "phases": {"steps": [100, 200]},
}


def with_changes(path: str, value: Any, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """A copy of ``base`` (default MINIMAL) with the dotted ``path`` set to ``value`` (tables created as needed)."""
    data = copy.deepcopy(MINIMAL if base is None else base)
    *tables, key = path.split(".")
    node = data
    for table in tables:
        node = node.setdefault(table, {})
    node[key] = value
    return data


def without(key: str) -> dict[str, Any]:
    data = copy.deepcopy(MINIMAL)
    del data[key]
    return data


def test_minimal_spec_gets_the_papers_defaults():
    spec = spec_from_dict(MINIMAL)
    assert spec.search_space == SearchSpace()
    assert (spec.search_space.learning_rate.low, spec.search_space.learning_rate.high) == (1e-6, 1e-2)
    assert spec.search_space.learning_rate.log and not spec.search_space.awr_temperature.log
    assert (spec.search_space.awr_temperature.low, spec.search_space.awr_temperature.high) == (0.0, 30.0)
    assert (spec.design.size, spec.design.sobol_seed, spec.design.m) == (64, 0, 6)
    assert spec.seeds == 5 and spec.evaluation.episodes_per_task == 2 and spec.evaluation.episodes_per_member == 10
    assert spec.device == "cpu" and spec.worker.members_per_worker == 64 and spec.checkpoints.keep == "all"
    assert spec.trials_per_claim == 12 and spec.dataset_dir is None and spec.num_phases == 2
    assert spec.agent_config() == agent_class("gciql").default_config()
    assert spec.dataset_name.env_name == "cube-single-v0"


def test_round_trip_through_json_is_exact():
    overrides = {"batch_size": 512, "actor_hidden": [32, 16], "sampling": {"gc_negative": False}}
    data = with_changes("agent_config", overrides)
    data["dataset_dir"] = "data"
    spec = spec_from_dict(data)
    stored = json.loads(json.dumps(spec.to_dict()))
    assert spec_from_dict(stored) == spec
    assert stored["agent_config"] == overrides
    calibrated = spec_from_dict(with_changes("phases", {"calibrate": True, "max_steps": 10_000}))
    assert spec_from_dict(json.loads(json.dumps(calibrated.to_dict()))) == calibrated
    assert hash(spec) == hash(spec_from_dict(stored))


def test_the_policy_dtype_reaches_the_evaluator_and_round_trips():
    import torch

    assert spec_from_dict(MINIMAL).evaluation.torch_policy_dtype == torch.float64
    spec = spec_from_dict(with_changes("evaluation.policy_dtype", "float32"))
    assert spec.evaluation.torch_policy_dtype == torch.float32
    assert spec_from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


def test_spec_is_frozen():
    spec = spec_from_dict(MINIMAL)
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.seeds = 3  # type: ignore[misc]


def test_agent_config_applies_overrides_over_the_agents_defaults():
    data = with_changes("agent_config", {"actor_hidden": [64, 64], "discount": 0.95, "awr_temperature": 1.5})
    data["agent"] = "CRL"  # names are case-insensitive and stored lower-case
    spec = spec_from_dict(data)
    config = spec.agent_config()
    assert spec.agent == "crl" and config.actor_hidden == (64, 64) and config.awr_temperature == 1.5
    assert config.discount == 0.95 and config.sampling.discount == 0.95  # the sampler follows the agent's γ
    assert config.sampling == dataclasses.replace(agent_class("crl").default_config().sampling, discount=0.95)
    assert config.value_hidden == (512, 512, 512)


def test_the_extractor_is_an_agent_config_field_and_gcivl_refuses_ddpgbc():
    spec = spec_from_dict(with_changes("agent_config.extractor", "ddpgbc"))
    assert spec.agent_config().extractor == "ddpgbc" and spec_from_dict(spec.to_dict()) == spec
    assert spec_from_dict(MINIMAL).agent_config().extractor == "awr"
    gcivl = with_changes("agent_config.extractor", "ddpgbc", {**MINIMAL, "agent": "gcivl"})
    with pytest.raises(SpecError, match="agent_config.extractor.*must be 'awr' for gcivl"):
        spec_from_dict(gcivl)
    with pytest.raises(SpecError, match="agent_config.extractor.*one of 'awr', 'ddpgbc'"):
        spec_from_dict(with_changes("agent_config.extractor", "td3"))
    with pytest.raises(SpecError, match="agent_config.extractor.*must be a string"):
        spec_from_dict(with_changes("agent_config.extractor", 1))


def test_partial_search_space_keeps_the_other_defaults():
    spec = spec_from_dict(with_changes("search_space", {"learning_rate": {"high": 1e-3}}))
    assert spec.search_space.learning_rate.low == 1e-6 and spec.search_space.learning_rate.high == 1e-3
    assert spec.search_space.learning_rate.log and spec.search_space.awr_temperature == SearchSpace().awr_temperature


def test_calibrated_phases_default_to_the_papers_grid():
    spec = spec_from_dict(with_changes("phases", {"calibrate": True}))
    assert spec.phases.steps is None and spec.num_phases == 4 and spec.phases.threshold == 0.95
    assert spec.phases.max_steps == 1_000_000 and list(spec.phases.eval_steps) == paper_eval_steps()
    scaled = spec_from_dict(with_changes("phases", {"calibrate": True, "count": 3, "max_steps": 100_000}))
    assert scaled.phases.eval_steps[0] == 100 and scaled.phases.eval_steps[-1] == 100_000 and scaled.num_phases == 3
    given = spec_from_dict(with_changes("phases", {"calibrate": True, "max_steps": 3000, "eval_steps": [1000, 3000]}))
    assert given.phases.eval_steps == (1000, 3000)


def test_study_names_are_one_based():
    spec = spec_from_dict(MINIMAL)
    assert spec.study_name(1) == "demo/phase-1" and spec.study_name(2) == "demo/phase-2"
    for bad in (0, 3, "1"):
        with pytest.raises(ValueError, match=r"1\.\.2"):
            spec.study_name(bad)  # type: ignore[arg-type]


def test_distributions_match_the_search_space():
    dists = spec_from_dict(MINIMAL).search_space.distributions()
    assert list(dists) == ["learning_rate", "awr_temperature"]
    assert (dists["learning_rate"].low, dists["learning_rate"].high, dists["learning_rate"].log) == (1e-6, 1e-2, True)
    assert (dists["awr_temperature"].low, dists["awr_temperature"].high) == (0.0, 30.0)


# Each case: the spec dict, the field the error must name, and a piece of what is allowed.
BAD_FIELDS = [
    (without("name"), "name", "missing"),
    (with_changes("name", "my landscape"), "name", "letters, digits, '-', '_' and '.'"),
    (with_changes("name", "../escape"), "name", "starting with a letter or digit"),
    (with_changes("name", "x" * 129), "name", "1–128 characters"),
    (without("agent"), "agent", "crl, gcbc, gciql, gcivl, hiql, qrl"),
    (with_changes("agent", "sac"), "agent", "must be one of crl, gcbc, gciql, gcivl, hiql, qrl"),
    (without("dataset"), "dataset", "OGBench dataset name"),
    (with_changes("dataset", "antmaze-medum-navigate-v0"), "dataset", "Did you mean antmaze-medium-navigate-v0"),
    (with_changes("dataset_dir", 3), "dataset_dir", "non-empty path string"),
    (with_changes("seed", 5), "seed", "Did you mean 'seeds'?"),
    (with_changes("seeds", 0), "seeds", "integer ≥ 1"),
    (with_changes("seeds", 2.5), "seeds", "integer ≥ 1"),
    (with_changes("device", "gpu"), "device", "cpu, cuda, cuda:<index>, mps or xpu"),
    (with_changes("device", "cuda:x"), "device", "cpu, cuda, cuda:<index>, mps or xpu"),
    (with_changes("search_space", 3), "search_space", "must be a table"),
    (with_changes("search_space.batch_sise", {"low": 1}), "search_space.batch_sise", "Did you mean 'batch_size'?"),
    (with_changes("search_space.momentum", {"low": 1}), "search_space.momentum", "learning_rate, awr_temperature"),
    (with_changes("search_space.learning_rate.lo", 1e-5), "search_space.learning_rate.lo", "Did you mean 'low'?"),
    (with_changes("search_space.learning_rate.low", 0.0), "search_space.learning_rate.low", "> 0 on a log scale"),
    (with_changes("search_space.learning_rate.low", 1.0), "search_space.learning_rate.low", "must be < high = 0.01"),
    (
        with_changes("search_space.learning_rate", {"low": 0.0, "log": False}),
        "search_space.learning_rate.low",
        "> 0 (η is a learning rate)",
    ),
    (with_changes("search_space.learning_rate.high", "big"), "search_space.learning_rate.high", "finite number"),
    (with_changes("search_space.learning_rate.log", "yes"), "search_space.learning_rate.log", "true or false"),
    (
        with_changes("search_space.awr_temperature", {"low": 30.0, "high": 0.0}),
        "search_space.awr_temperature.low",
        "must be < high = 0.0",
    ),
    (with_changes("search_space.awr_temperature.low", -1.0), "search_space.awr_temperature.low", "≥ 0"),
    (with_changes("search_space.awr_temperature.log", True), "search_space.awr_temperature.low", "> 0 on a log scale"),
    (with_changes("design.size", 48), "design.size", "power of two"),
    (with_changes("design.size", 1), "design.size", "power of two 2^m ≥ 2"),
    (with_changes("design.size", 64.0), "design.size", "power of two"),
    (with_changes("design.sobol_seed", -1), "design.sobol_seed", "integer ≥ 0"),
    (with_changes("design.sise", 64), "design.sise", "Did you mean 'size'?"),
    (without("phases"), "phases", "steps = [t_1, …, t_P]"),
    (with_changes("phases", {}), "phases", "calibrate = true"),
    (with_changes("phases", {"calibrate": False}), "phases", "steps = [t_1, …, t_P]"),
    (with_changes("phases.steps", [100, 100]), "phases.steps", "strictly increasing"),
    (with_changes("phases.steps", [200, 100]), "phases.steps", "strictly increasing"),
    (with_changes("phases.steps", []), "phases.steps", "non-empty list"),
    (with_changes("phases.steps", [0, 100]), "phases.steps", "integers ≥ 1"),
    (with_changes("phases.steps", [100.5]), "phases.steps", "integers ≥ 1"),
    (with_changes("phases.steps", 100), "phases.steps", "list"),
    (with_changes("phases.calibrate", True), "phases.calibrate", "not both"),
    (with_changes("phases.count", 4), "phases.count", "only used with calibrate = true"),
    (with_changes("phases", {"calibrate": "yes"}), "phases.calibrate", "true or false"),
    (with_changes("phases", {"calibrate": True, "count": 0}), "phases.count", "integer ≥ 1"),
    (with_changes("phases", {"calibrate": True, "max_steps": 2}), "phases.max_steps", "integer ≥ count = 4"),
    (with_changes("phases", {"calibrate": True, "threshold": 1.5}), "phases.threshold", "(0, 1]"),
    (with_changes("phases", {"calibrate": True, "threshold": 0}), "phases.threshold", "(0, 1]"),
    (
        with_changes("phases", {"calibrate": True, "eval_steps": [1000, 5000]}),
        "phases.eval_steps",
        "must end at max_steps = 1000000",
    ),
    (with_changes("phases", {"calibrate": True, "eval_steps": [5, 1]}), "phases.eval_steps", "strictly increasing"),
    (with_changes("phases.step", [1]), "phases.step", "Did you mean 'steps'?"),
    (with_changes("evaluation.episodes_per_task", 0), "evaluation.episodes_per_task", "integer ≥ 1"),
    (with_changes("evaluation.eval_seed", -3), "evaluation.eval_seed", "integer ≥ 0"),
    (with_changes("evaluation.episodes", 10), "evaluation.episodes", "episodes_per_task, eval_seed"),
    (with_changes("evaluation.policy_dtype", "float16"), "evaluation.policy_dtype", '"float64", "float32"'),
    (with_changes("worker.members_per_worker", 0), "worker.members_per_worker", "integer ≥ 1"),
    (with_changes("worker.members_per_worker", 3), "worker.members_per_worker", "≥ seeds = 5"),
    (with_changes("checkpoints.keep", "some"), "checkpoints.keep", '"all", "best", "none"'),
    (with_changes("agent_config", 3), "agent_config", "table of AgentConfig fields"),
    (with_changes("agent_config.hiden", [64]), "agent_config.hiden", "actor_hidden, value_hidden"),
    (with_changes("agent_config.batch_size", 1), "agent_config.batch_size", "must be an integer >= 2"),
    (with_changes("agent_config.batch_size", "big"), "agent_config.batch_size", "must be an integer"),
    (with_changes("agent_config.batch_size", 256.0), "agent_config.batch_size", "must be an integer"),
    (with_changes("agent_config.layer_norm", 1), "agent_config.layer_norm", "true or false"),
    (with_changes("agent_config.actor_hidden", []), "agent_config.actor_hidden", "positive integer layer widths"),
    (with_changes("agent_config.value_hidden", [64, 0]), "agent_config.value_hidden", "positive integer layer widths"),
    (with_changes("agent_config.discount", 1.0), "agent_config.discount", "open interval (0, 1)"),
    (with_changes("agent_config.learning_rate", 0.0), "agent_config.learning_rate", "> 0"),
    (
        with_changes("agent_config.sampling", {"value_p_curgoal": 0.5}),
        "agent_config.sampling.value_p_curgoal",
        "must sum to 1",
    ),
    (with_changes("agent_config.sampling", {"value_p_curgol": 0.5}), "agent_config.sampling.value_p_curgol", "Did you"),
    (with_changes("agent_config.sampling", {"discount": 0.5}), "agent_config.sampling.discount", "set discount"),
    (
        with_changes("agent_config.sampling", {"gc_negative": "no"}),
        "agent_config.sampling.gc_negative",
        "true or false",
    ),
]


@pytest.mark.parametrize(
    ("data", "field", "allowed"), BAD_FIELDS, ids=[f"{c[1]}-{i}" for i, c in enumerate(BAD_FIELDS)]
)
def test_bad_fields_are_named_with_what_is_allowed(data, field, allowed):
    with pytest.raises(SpecError) as info:
        spec_from_dict(data)
    err = info.value
    assert err.field == field
    assert str(err).startswith(f"{field}: ")
    assert allowed in str(err)
    assert isinstance(err, GcrlHpoError)


def test_bad_values_are_shown_in_the_message():
    with pytest.raises(SpecError, match=r"^design\.size: 48 is invalid"):
        spec_from_dict(with_changes("design.size", 48))
    with pytest.raises(SpecError, match=r'^checkpoints\.keep: "some" is invalid'):
        spec_from_dict(with_changes("checkpoints.keep", "some"))


def test_errors_from_a_file_name_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        'name = "demo"\nagent = "gciql"\ndataset = "cube-single-play-v0"\nseeds = 0\n[phases]\nsteps = [1]\n'
    )
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert str(info.value).startswith(f"{path}: seeds: 0 is invalid") and info.value.field == "seeds"
    assert info.value.source == str(path)


def test_malformed_toml_names_the_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "demo"\nagent = "gciql"\ndataset = cube-single-play-v0\n')
    with pytest.raises(SpecError) as info:
        load_spec(path)
    message = str(info.value)
    assert message.startswith(f"{path}: malformed TOML") and "line 3" in message and info.value.field is None


def test_duplicate_toml_keys_are_malformed(tmp_path):
    path = tmp_path / "dup.toml"
    path.write_text('name = "a"\nname = "b"\n')
    with pytest.raises(SpecError, match="malformed TOML.*line 2"):
        load_spec(path)


def test_missing_file_is_a_spec_error(tmp_path):
    with pytest.raises(SpecError, match="does not exist"):
        load_spec(tmp_path / "nope.toml")


def test_direct_construction_is_validated_too():
    with pytest.raises(SpecError) as info:
        LandscapeSpec(name="x", agent="qrl", dataset="scene-play-v0", phases=PhaseSpec(steps=(5,)), seeds=0)
    assert info.value.field == "seeds"
    with pytest.raises(SpecError) as info:
        PhaseSpec(steps=(5, 4))
    assert info.value.field == "steps"


# ---------------------------------------------------------------------------------------------------------------------
# The shipped study files.


def test_every_study_file_validates():
    files = sorted(STUDIES.rglob("*.toml"))
    assert len(files) == 27  # 24 paper files (6 agents × 4 datasets), quickstart, quickstart-3axis and quickstart-tune
    names = [load_spec(path).name for path in files]
    assert len(set(names)) == len(names), "landscape names must be unique across the shipped studies"


def test_quickstart_is_small_and_matches_its_description():
    spec = load_spec(STUDIES / "quickstart.toml")
    assert (spec.name, spec.agent, spec.dataset, spec.dataset_dir) == (
        "quickstart",
        "gcivl",
        "pointmaze-medium-navigate-v0",
        "data",
    )
    assert spec.design.size == 16 and spec.seeds == 2 and spec.phases.steps == (1000, 2000)
    assert spec.worker.members_per_worker == 32 and spec.worker.env_workers == 2 and spec.device == "cpu"
    evaluation = spec.evaluation  # what the spec's comments and the README say it trades for a 3-minute demo
    assert (evaluation.episodes_per_task, evaluation.max_episode_steps, evaluation.policy_dtype) == (1, 600, "float32")
    config = spec.agent_config()
    assert config.actor_hidden == (64, 64) and config.value_hidden == (64, 64) and config.batch_size == 64
    assert spec.trials_per_claim == spec.design.size  # one worker trains the whole design as one batch
    assert (spec.diagnostics.negative_goals, spec.diagnostics.negatives) == ("cross", 63)


def test_new_specs_default_to_cross_goal_negatives_and_stored_old_ones_read_as_random():
    from gcrl_hpo.landscape.execution import identity_differences

    new = spec_from_dict(MINIMAL)  # names no negatives: the paper's B × B cross-goal matrix
    assert (new.diagnostics.negative_goals, new.diagnostics.negatives) == ("cross", 255)
    assert new.to_dict()["diagnostics"] == {
        "batches": 10,
        "batch_size": 256,
        "negatives": 255,
        "negative_goals": "cross",
    }
    assert spec_from_dict(json.loads(json.dumps(new.to_dict()))) == new
    # A spec stored before negative_goals existed always carries negatives = K (every default written out): random.
    old_dict = new.to_dict()
    old_dict["diagnostics"] = {"batches": 10, "batch_size": 256, "negatives": 255}
    old = spec_from_dict(old_dict)
    assert (old.diagnostics.negative_goals, old.diagnostics.negatives) == ("random", 255)
    assert spec_from_dict(old.to_dict()) == old  # and it stays random once written back
    # the kind is identity: resuming the old landscape with a spec that names no negatives is refused by name
    assert identity_differences(old_dict, new) == [("diagnostics.negative_goals", "random", "cross")]
    explicit = spec_from_dict(with_changes("diagnostics.negatives", 255))
    assert explicit.diagnostics.negative_goals == "random" and identity_differences(old_dict, explicit) == []
    small = spec_from_dict(with_changes("diagnostics.batch_size", 64))
    assert (small.diagnostics.negative_goals, small.diagnostics.negatives) == ("cross", 63)
    random = spec_from_dict(with_changes("diagnostics.negative_goals", "random"))
    assert (random.diagnostics.negative_goals, random.diagnostics.negatives) == ("random", 255)


@pytest.mark.parametrize(
    ("diagnostics", "message"),
    [
        ({"negative_goals": "future"}, 'diagnostics.negative_goals: "future" is invalid: must be one of "cross"'),
        ({"negative_goals": "cross", "negatives": 63}, "batch_size − 1 = 255 anchors' goals; leave negatives out"),
        ({"negative_goals": "random", "negatives": 0}, "diagnostics.negatives: 0 is invalid: must be an integer ≥ 1"),
    ],
)
def test_bad_negatives_are_named(diagnostics, message):
    with pytest.raises(SpecError) as err:
        spec_from_dict({**MINIMAL, "diagnostics": diagnostics})
    assert message in str(err.value)


@pytest.mark.parametrize(("agent", "dataset"), sorted(PAPER_PHASE_STEPS))
def test_paper_study_files_match_the_papers_settings(agent, dataset):
    spec = load_spec(STUDIES / "paper" / dataset / f"{agent}.toml")
    assert spec.agent == agent and spec.dataset == dataset
    assert spec.phases.steps == PAPER_PHASE_STEPS[(agent, dataset)]
    assert spec.design.size == 64 and spec.seeds == 5 and spec.evaluation.episodes_per_member == 10
    assert spec.search_space == SearchSpace() and spec.device == "cuda" and spec.dataset_dir is None
    assert spec.agent_overrides == {} and spec.agent_config() == AGENTS[agent].default_config()
    assert spec.trials_per_claim == spec.design.size and spec.worker.compile  # a phase is one batched, compiled job


# ---------------------------------------------------------------------------------------------------------------------
# Search spaces in d dimensions.

# What a spec with the default (η, α) space stored before extra axes existed.
OLD_SEARCH_SPACE = {
    "learning_rate": {"low": 1e-06, "high": 0.01, "log": True},
    "awr_temperature": {"low": 0.0, "high": 30.0, "log": False},
}
EXTRA_AXES = {
    "sampling": {"value_p_randomgoal": {"low": 0.0, "high": 0.6}},
    "batch_size": {"low": 256, "high": 1024, "log": True, "type": "int"},
    "expectile": {"low": 0.6, "high": 0.95},
}
ONE_PHASE = {**MINIMAL, "phases": {"steps": [100]}}


def test_a_two_dimensional_space_is_stored_exactly_as_before():
    spec = spec_from_dict(MINIMAL)
    stored = spec.to_dict()["search_space"]
    assert stored == OLD_SEARCH_SPACE and list(stored) == ["learning_rate", "awr_temperature"]
    assert json.dumps(stored) == json.dumps(OLD_SEARCH_SPACE)
    assert all(list(d) == ["low", "high", "log"] for d in stored.values())  # no type, no step
    old = with_changes("search_space", copy.deepcopy(OLD_SEARCH_SPACE))
    assert spec_from_dict(old) == spec and spec_from_dict(old).to_dict() == spec.to_dict()
    assert spec.search_space.names == ("learning_rate", "awr_temperature") and spec.search_space.ndim == 2
    assert SearchSpace(learning_rate=Dimension(1e-5, 1e-3, log=True)).awr_temperature == Dimension(0.0, 30.0)


def test_extra_axes_are_in_canonical_order_whatever_the_files_order():
    spec = spec_from_dict(with_changes("search_space", copy.deepcopy(EXTRA_AXES), ONE_PHASE))
    space = spec.search_space
    names = ("learning_rate", "awr_temperature", "batch_size", "expectile", "sampling.value_p_randomgoal")
    assert space.names == names and space.extra_names == names[2:] and space.ndim == 5
    stored = spec.to_dict()["search_space"]
    assert list(stored) == list(names)
    assert stored["batch_size"] == {"low": 256, "high": 1024, "log": True, "type": "int"}
    assert stored["sampling.value_p_randomgoal"] == {"low": 0.0, "high": 0.6, "log": False}
    back = spec_from_dict(json.loads(json.dumps(spec.to_dict())))  # the stored dotted form reads back
    assert back == spec and hash(back) == hash(spec)
    reordered = dict(reversed(list(EXTRA_AXES.items())))
    assert spec_from_dict(with_changes("search_space", reordered, ONE_PHASE)).search_space == space
    assert space.dimension("batch_size") == Dimension(256, 1024, log=True, type="int")
    with pytest.raises(KeyError, match="tau"):
        space.dimension("tau")
    direct = SearchSpace(extra={"expectile": Dimension(0.6, 0.95), "batch_size": Dimension(256, 1024, True, "int")})
    assert direct.extra_names == ("batch_size", "expectile") and hash(direct) == hash(
        SearchSpace.from_dimensions(
            {"batch_size": Dimension(256, 1024, True, "int"), "expectile": Dimension(0.6, 0.95)}
        )
    )


def test_a_toml_file_with_extra_axes(tmp_path):
    path = tmp_path / "d4.toml"
    path.write_text(
        'name = "d4"\nagent = "gcivl"\ndataset = "pointmaze-medium-navigate-v0"\n[phases]\nsteps = [1000]\n'
        '[search_space.value_width]\nlow = 64\nhigh = 512\nstep = 64\ntype = "int"\n'
        "[search_space.sampling.value_p_curgoal]\nlow = 0.0\nhigh = 0.5\n"
    )
    spec = load_spec(path)
    assert spec.search_space.extra_names == ("value_width", "sampling.value_p_curgoal")
    assert spec.search_space.dimension("value_width").to_dict() == {
        "low": 64,
        "high": 512,
        "log": False,
        "type": "int",
        "step": 64,
    }


def test_distributions_of_extra_axes():
    from optuna.distributions import FloatDistribution, IntDistribution

    data = with_changes("search_space.latent_dim", {"low": 64, "high": 512, "step": 64, "type": "int"}, ONE_PHASE)
    data["search_space"]["w_max"] = {"low": 10.0, "high": 1000.0, "log": True}
    dists = spec_from_dict(data).search_space.distributions()
    assert list(dists) == ["learning_rate", "awr_temperature", "w_max", "latent_dim"]
    assert dists["latent_dim"] == IntDistribution(64, 512, log=False, step=64)
    assert dists["w_max"] == FloatDistribution(10.0, 1000.0, log=True)


def test_dimension_rules_are_optunas():
    assert Dimension(1, 8, log=True, type="int").to_dict() == {"low": 1, "high": 8, "log": True, "type": "int"}
    assert Dimension(0, 8, type="int", step=1) == Dimension(0, 8, type="int")  # step 1 is the default
    assert Dimension(0, 8, type="int", step=2).grid_step == 2 and Dimension(0, 8, type="int").grid_step == 1
    assert Dimension(1, 2).to_dict() == {"low": 1.0, "high": 2.0, "log": False}
    bad = [
        (dict(low=0.5, high=8, type="int"), "low", "must be an integer"),
        (dict(low=1, high=8.0, type="int"), "high", "must be an integer"),
        (dict(low=0, high=8, log=True, type="int"), "low", "≥ 1 on an integer log scale"),
        (dict(low=0, high=9, type="int", step=2), "step", "must divide high − low = 9"),
        (dict(low=1, high=9, log=True, type="int", step=2), "step", "left out on a log scale"),
        (dict(low=0.0, high=1.0, step=1), "step", 'only for integer axes (type = "int")'),
        (dict(low=0, high=8, type="int", step=0), "step", "integer ≥ 1"),
        (dict(low=0, high=8, type="integer"), "type", '"float", "int"'),
        (dict(low=5, high=4, type="int"), "low", "must be < high = 4"),  # low = high pins it (test_pinned_axes)
    ]
    for kwargs, field, allowed in bad:
        with pytest.raises(SpecError) as info:
            Dimension(**kwargs)
        assert info.value.field == field and allowed in str(info.value), kwargs


def _axis(name: str, table: dict[str, Any], base: dict[str, Any] | None = None) -> dict[str, Any]:
    data = copy.deepcopy(ONE_PHASE if base is None else base)
    node = data.setdefault("search_space", {})
    *tables, key = name.split(".")
    for t in tables:
        node = node.setdefault(t, {})
    node[key] = table
    return data


INT_AXIS = {"low": 64, "high": 256, "type": "int"}
NINE_AXES = {
    "batch_size": INT_AXIS,
    "sampling": {"value_p_curgoal": {"low": 0.0, "high": 0.5}},
    **{name: {"low": 0.01, "high": 0.1} for name in ("tau", "w_max", "dual_margin", "expectile", "discount")},
}
BAD_AXES = [
    (_axis("batch_sise", INT_AXIS), "search_space.batch_sise", "Did you mean 'batch_size'?"),
    (
        _axis("sampling.value_p_randomgol", {"low": 0.0, "high": 0.5}),
        "search_space.sampling.value_p_randomgol",
        "Did you mean 'sampling.value_p_randomgoal'?",
    ),
    (_axis("batch_size", {"low": 64, "high": 256}), "search_space.batch_size.type", 'give type = "int"'),
    (_axis("expectile", {"low": 1, "high": 2, "type": "int"}), "search_space.expectile.type", "real-valued field"),
    (_axis("learning_rate", {"type": "int"}), "search_space.learning_rate.type", "real-valued field"),
    (_axis("batch_size", {"low": 64, "type": "int"}), "search_space.batch_size.high", "needs both bounds"),
    (_axis("batch_size", {"low": 64.0, "high": 256, "type": "int"}), "search_space.batch_size.low", "an integer"),
    (_axis("batch_size", {"low": 64, "high": 256, "type": "int", "stp": 2}), "search_space.batch_size.stp", "'step'"),
    (_axis("expectile", {"low": 0.5, "high": 1.0}), "search_space.expectile.high", "must be in (0, 1)"),
    (_axis("batch_size", {"low": 1, "high": 256, "type": "int"}), "search_space.batch_size.low", "integer >= 2"),
    (_axis("discount", {"low": 0.9, "high": 1.0}), "search_space.discount.high", "(0, 1)"),
    (
        _axis("sampling.value_p_curgoal", {"low": 0.0, "high": 1.5}),
        "search_space.sampling.value_p_curgoal.high",
        "[0, 1]",
    ),
    (_axis("actor_width", INT_AXIS, MINIMAL), "search_space.actor_width", "use one phase"),
    (_axis("latent_dim", INT_AXIS, MINIMAL), "search_space.latent_dim", "use one phase"),
    (
        _axis("tau", {"low": 0.001, "high": 0.01}, with_changes("agent_config.tau", 0.005, ONE_PHASE)),
        "search_space.tau",
        "also set in [agent_config] (agent_config.tau)",
    ),
    (
        _axis(
            "sampling.value_p_curgoal",
            {"low": 0.0, "high": 0.5},
            with_changes("agent_config.sampling", {"value_p_curgoal": 0.5, "value_p_trajgoal": 0.2}, ONE_PHASE),
        ),
        "search_space.sampling.value_p_curgoal",
        "agent_config.sampling.value_p_curgoal",
    ),
    (
        _axis(
            "sampling.actor_p_curgoal",
            {"low": 0.0, "high": 0.5},
            _axis("sampling.actor_p_trajgoal", {"low": 0.1, "high": 0.5}),
        ),
        "search_space.sampling.actor_p_trajgoal",
        "at most one of",
    ),
    (
        _axis("sampling.actor_p_trajgoal", {"low": 0.5, "high": 1.0}),
        "search_space.sampling.actor_p_trajgoal",
        "sampling.actor_p_curgoal and sampling.actor_p_randomgoal are both 0",
    ),
    (with_changes("search_space", NINE_AXES, ONE_PHASE), "search_space", "at most 8"),
]


@pytest.mark.parametrize(("data", "field", "allowed"), BAD_AXES, ids=[f"{c[1]}-{i}" for i, c in enumerate(BAD_AXES)])
def test_bad_axes_are_named_with_the_fix(data, field, allowed):
    with pytest.raises(SpecError) as info:
        spec_from_dict(data)
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}: ") and allowed in str(info.value)


def test_axes_that_are_fine():
    # A width axis with [agent_config] setting the depth; a goal probability whose partners are not both zero; η and
    # α in [agent_config] (their defaults) next to their axes, as before.
    data = _axis("actor_width", INT_AXIS, with_changes("agent_config.actor_hidden", [32, 32], ONE_PHASE))
    data = _axis("sampling.actor_p_curgoal", {"low": 0.0, "high": 0.5}, data)
    data["agent_config"]["awr_temperature"] = 1.0
    spec = spec_from_dict(data)
    assert spec.search_space.extra_names == ("actor_width", "sampling.actor_p_curgoal")
    # Per-member axes may span several phases.
    assert spec_from_dict(_axis("expectile", {"low": 0.6, "high": 0.9}, MINIMAL)).num_phases == 2


def test_gcbc_pins_alpha_and_refuses_it_as_an_axis():
    spec = spec_from_dict(with_changes("agent", "gcbc"))
    alpha = spec.search_space.awr_temperature
    assert (alpha.low, alpha.high) == (0.0, 0.0) and spec.search_space.swept_names == ("learning_rate",)
    assert spec_from_dict(spec.to_dict()) == spec  # the pinned α round-trips
    swept = with_changes("search_space", {"awr_temperature": {"low": 0.0, "high": 10.0}}, with_changes("agent", "gcbc"))
    with pytest.raises(SpecError, match=r"search_space.awr_temperature: gcbc has no α .* leave out"):
        spec_from_dict(swept)
    pinned = with_changes("search_space", {"awr_temperature": {"low": 1.0, "high": 1.0}}, with_changes("agent", "gcbc"))
    assert spec_from_dict(pinned).search_space.awr_temperature.low == 1.0  # pinned elsewhere: allowed, unused


def test_hiql_takes_its_ogbench_defaults_and_its_own_fields():
    spec = spec_from_dict(with_changes("agent_config", {"subgoal_steps": 10}, with_changes("agent", "hiql")))
    config = spec.agent_config()
    assert (config.expectile, config.awr_temperature, config.rep_dim, config.subgoal_steps) == (0.7, 3.0, 10, 10)
    with pytest.raises(SpecError, match="subgoal_steps"):
        spec_from_dict(with_changes("agent_config", {"subgoal_steps": 0}, with_changes("agent", "hiql")))


@pytest.mark.parametrize("dataset", sorted({dataset for _, dataset in PAPER_PHASE_STEPS}))
@pytest.mark.parametrize("agent", ["hiql", "gcbc"])
def test_hiql_and_gcbc_paper_style_files_calibrate_their_phases(agent, dataset):
    spec = load_spec(STUDIES / "paper" / dataset / f"{agent}.toml")
    assert spec.agent == agent and spec.dataset == dataset and spec.name == f"paper-{agent}-{dataset}"
    assert spec.phases.calibrate and spec.phases.count == 4 and spec.phases.max_steps == 1_000_000
    assert spec.phases.threshold == 0.95 and spec.phases.eval_steps == tuple(paper_eval_steps())
    assert spec.design.size == 64 and spec.seeds == 5 and spec.evaluation.episodes_per_member == 10
    assert spec.agent_overrides == {} and spec.agent_config() == AGENTS[agent].default_config()
    swept = ("learning_rate", "awr_temperature") if agent == "hiql" else ("learning_rate",)
    assert spec.search_space.swept_names == swept and spec.worker.compile


def test_hiql_sweeps_its_levels_temperatures_and_the_others_may_not():
    levels = {"high_alpha": {"low": 0.0, "high": 10.0}, "low_alpha": {"low": 1.0, "high": 1.0}}
    spec = spec_from_dict(with_changes("search_space", levels, with_changes("agent", "hiql")))
    assert spec.search_space.swept_names == ("learning_rate", "awr_temperature", "high_alpha")
    with pytest.raises(SpecError, match=r"search_space.high_alpha: is HIQL's .* gcivl has one α"):
        spec_from_dict(with_changes("search_space", levels, with_changes("agent", "gcivl")))
