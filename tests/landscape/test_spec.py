"""Landscape specs: defaults, round trips, every bad field named with what is allowed, and the shipped study files."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from gcrl_hpo.agents import AGENTS, agent_class
from gcrl_hpo.errors import GcrlHpoError
from gcrl_hpo.landscape.phases import PAPER_PHASE_STEPS, paper_eval_steps
from gcrl_hpo.landscape.spec import LandscapeSpec, PhaseSpec, SearchSpace, SpecError, load_spec, spec_from_dict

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
    (without("agent"), "agent", "crl, gciql, gcivl, qrl"),
    (with_changes("agent", "sac"), "agent", "must be one of crl, gciql, gcivl, qrl"),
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
    assert len(files) == 17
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
    assert spec.design.size == 16 and spec.seeds == 2 and spec.phases.steps == (1500, 3000)
    assert spec.evaluation.episodes_per_task == 2 and spec.worker.members_per_worker == 32 and spec.device == "cpu"
    config = spec.agent_config()
    assert config.actor_hidden == (64, 64) and config.value_hidden == (64, 64) and config.batch_size == 256
    assert spec.trials_per_claim == spec.design.size  # one worker trains the whole design as one batch
    assert (spec.diagnostics.negative_goals, spec.diagnostics.negatives) == ("cross", 127)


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
