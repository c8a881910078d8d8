"""``bench/bench_lockstep.py`` copies every parameter of OGBench's six agents into ours, each into its own place."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcrl_hpo.agents.config import AGENT_NAMES
from gcrl_hpo.agents.registry import agent_class, make_agent

# OGBench's parameter trees (path → shape) at hidden widths (8, 8), 2-dimensional observations and actions.
TREES = json.loads((Path(__file__).parent / "fixtures" / "ogbench_param_trees.json").read_text())["trees"]


def _agent(name: str):
    config = agent_class(name).default_config().replace(actor_hidden=(8, 8), value_hidden=(8, 8))
    return make_agent(name, config, 2, 2)


def _saved(tree: dict[str, list[int]]) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """``init/<path>`` with each array filled with its own number (its position in the tree), and those numbers."""
    numbers = {path: float(n) for n, path in enumerate(tree)}
    return {f"init/{path}": np.full(shape, numbers[path], dtype=np.float32) for path, shape in tree.items()}, numbers


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_every_ogbench_parameter_lands_once_in_its_own_place(load_bench, name):
    bench = load_bench("bench_lockstep")
    agent, tree = _agent(name), TREES[name]
    saved, numbers = _saved(tree)
    views = agent.layout.unpack(bench.flat_row(agent, saved, "init"))  # checks every shape
    used = [bench.flax_name(name, spec.name) for spec in agent.layout.specs]
    if agent.target_group is not None:
        target = agent.target_layout
        used_by_target = [bench.flax_name(name, spec.name, target=True) for spec in target.specs]
        target_views = target.unpack(bench.flat_row(agent, saved, "init", target, target=True))
        for spec, path in zip(target.specs, used_by_target, strict=True):
            assert path.startswith("modules_target_") and (target_views[spec.name] == numbers[path]).all()
        used += used_by_target
    assert sorted(used) == sorted(tree)  # every OGBench parameter, each once
    for spec in agent.layout.specs:
        assert (views[spec.name] == numbers[bench.flax_name(name, spec.name)]).all(), spec.name


def test_places_read_off_by_hand(load_bench):
    bench = load_bench("bench_lockstep")
    for name, ours, theirs in [
        ("hiql", "value/v/1/ln_scale", "modules_value/value_net/LayerNorm_1/scale"),
        ("hiql", "goal_rep/phi/2/w", "modules_goal_rep/layers_0/Dense_2/kernel"),
        ("hiql", "actor/high/mean/b", "modules_high_actor/mean_net/bias"),
        ("gciql", "critic/q/0/w", "modules_critic/value_net/Dense_0/kernel"),
        ("qrl", "value/iqe/alpha_logit", "modules_value/alpha/value"),
        ("qrl", "dual/lambda/log", "modules_lam/log_value"),
        ("crl", "critic/psi/2/b", "modules_critic/psi/Dense_2/bias"),
        ("gcbc", "actor/pi/mean/w", "modules_actor/mean_net/kernel"),
    ]:
        assert bench.flax_name(name, ours) == theirs
    assert bench.flax_name("gcivl", "value/v/0/b", target=True) == "modules_target_value/value_net/Dense_0/bias"


def test_a_shape_that_differs_is_refused(load_bench):
    bench = load_bench("bench_lockstep")
    saved, _ = _saved({**TREES["gcbc"], "modules_actor/mean_net/kernel": [8, 3]})
    with pytest.raises(ValueError, match="actor/pi/mean/w"):
        bench.flat_row(_agent("gcbc"), saved, "init")


def test_sampler_statistics_of_a_hand_made_batch(load_bench):
    bench = load_bench("bench_lockstep")
    s = np.zeros((1, 2, 2), dtype=np.float32)
    batches = {
        "observations": s,
        "next_observations": s + [[[0.0, 1.0], [0.0, 0.0]]],
        "value_goals": s + [[[3.0, 4.0], [0.0, 0.0]]],
        "masks": np.array([[1.0, 0.0]]),
    }
    stats = bench.sampler_statistics(batches)
    assert stats["‖value_goals − s‖"].tolist() == [5.0, 0.0]
    assert stats["value_goals = s"].tolist() == [0.0, 1.0]
    assert stats["‖next_observations − s‖"].tolist() == [1.0, 0.0]
    assert "next_observations = s" not in stats
    assert stats["masks"].tolist() == [1.0, 0.0]


# The configs of the recorded OGBench runs (tests/fixtures/ogbench_lockstep/README.md), as our configs.
RECORDED = Path(__file__).parent / "fixtures" / "ogbench_lockstep"


def _recorded_config(name: str):
    config = agent_class(name).default_config().replace(actor_hidden=(8, 8), value_hidden=(8, 8), batch_size=16)
    return config.replace(latent_dim=16) if name in ("qrl", "crl") else config


@pytest.mark.parametrize("name", AGENT_NAMES)
def test_five_steps_reproduce_ogbench_recorded_losses_and_parameters(load_bench, goal_dataset_factory, name):
    bench = load_bench("bench_lockstep")
    saved = dict(np.load(RECORDED / f"{name}.npz"))
    agent = make_agent(name, _recorded_config(name), 2, 2)
    trainer, losses, _ = bench.lockstep(agent, goal_dataset_factory(obs_dim=2, action_dim=2), saved, steps=5)
    for ours, theirs in bench.LOCKSTEP_LOSSES[name].items():
        np.testing.assert_allclose(losses[ours], saved[f"info/{theirs}"], rtol=1e-4, atol=1e-6, err_msg=ours)
    init, final = (agent.layout.unpack(bench.flat_row(agent, saved, stage)) for stage in ("init", "final"))
    ours = agent.layout.unpack(trainer.state.params)
    # QRL's latent bias: the IQE distance of φ(s), φ(g) does not change when both shift alike, so its exact gradient
    # is 0. OGBench's sums cancel to exactly 0 (φ(s) and φ(g) are separate passes); ours, one pass over [s; s'; g],
    # leave a float32 residue near Adam's ε, which moves it by a fraction of η per step, and nothing else.
    invariant = {f"value/phi/{len(agent.config.value_hidden)}/b"} if name == "qrl" else set()
    moved = sum(float((final[n] - init[n]).square().sum()) for n in final) ** 0.5
    apart = sum(float((ours[n] - final[n]).square().sum()) for n in final if n not in invariant) ** 0.5
    assert moved > 0 and apart < 1e-3 * moved
    for n in invariant:
        assert float((ours[n] - final[n]).abs().max()) < 5 * agent.config.learning_rate  # at most η per step
