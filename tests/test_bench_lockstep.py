"""``bench/bench_lockstep.py`` copies every parameter of OGBench's agents into ours, each into its own place."""

from __future__ import annotations

import numpy as np
import pytest

from gcrl_hpo.agents.registry import agent_class, make_agent

# OGBench's parameter trees (``agent.network.params`` of ``HIQLAgent.create`` / ``GCBCAgent.create``, printed from
# OGBench 1.2.2) for 2-dimensional observations and actions, hidden widths (8, 8), rep_dim 10.
HIQL_TREE = {
    "modules_goal_rep/layers_0/Dense_0/kernel": (4, 8), "modules_goal_rep/layers_0/Dense_0/bias": (8,),
    "modules_goal_rep/layers_0/LayerNorm_0/scale": (8,), "modules_goal_rep/layers_0/LayerNorm_0/bias": (8,),
    "modules_goal_rep/layers_0/Dense_1/kernel": (8, 8), "modules_goal_rep/layers_0/Dense_1/bias": (8,),
    "modules_goal_rep/layers_0/LayerNorm_1/scale": (8,), "modules_goal_rep/layers_0/LayerNorm_1/bias": (8,),
    "modules_goal_rep/layers_0/Dense_2/kernel": (8, 10), "modules_goal_rep/layers_0/Dense_2/bias": (10,),
    "modules_value/value_net/Dense_0/kernel": (2, 12, 8), "modules_value/value_net/Dense_0/bias": (2, 8),
    "modules_value/value_net/LayerNorm_0/scale": (2, 8), "modules_value/value_net/LayerNorm_0/bias": (2, 8),
    "modules_value/value_net/Dense_1/kernel": (2, 8, 8), "modules_value/value_net/Dense_1/bias": (2, 8),
    "modules_value/value_net/LayerNorm_1/scale": (2, 8), "modules_value/value_net/LayerNorm_1/bias": (2, 8),
    "modules_value/value_net/Dense_2/kernel": (2, 8, 1), "modules_value/value_net/Dense_2/bias": (2, 1),
    "modules_low_actor/actor_net/Dense_0/kernel": (12, 8), "modules_low_actor/actor_net/Dense_0/bias": (8,),
    "modules_low_actor/actor_net/Dense_1/kernel": (8, 8), "modules_low_actor/actor_net/Dense_1/bias": (8,),
    "modules_low_actor/mean_net/kernel": (8, 2), "modules_low_actor/mean_net/bias": (2,),
    "modules_high_actor/actor_net/Dense_0/kernel": (4, 8), "modules_high_actor/actor_net/Dense_0/bias": (8,),
    "modules_high_actor/actor_net/Dense_1/kernel": (8, 8), "modules_high_actor/actor_net/Dense_1/bias": (8,),
    "modules_high_actor/mean_net/kernel": (8, 10), "modules_high_actor/mean_net/bias": (10,),
}  # fmt: skip
GCBC_TREE = {
    "modules_actor/actor_net/Dense_0/kernel": (4, 8), "modules_actor/actor_net/Dense_0/bias": (8,),
    "modules_actor/actor_net/Dense_1/kernel": (8, 8), "modules_actor/actor_net/Dense_1/bias": (8,),
    "modules_actor/mean_net/kernel": (8, 2), "modules_actor/mean_net/bias": (2,),
}  # fmt: skip


def _saved(tree: dict[str, tuple[int, ...]], target: bool) -> dict[str, np.ndarray]:
    """``init/<path>``: each array filled with its own number (its position), the target's with that number + 1000."""
    saved = {}
    for number, (path, shape) in enumerate(tree.items()):
        saved[f"init/{path}"] = np.full(shape, number, dtype=np.float32)
        if target and path.startswith("modules_value/"):
            saved[f"init/{path.replace('modules_', 'modules_target_', 1)}"] = np.full(shape, number + 1000.0)
    return saved


@pytest.mark.parametrize("name, tree", [("hiql", HIQL_TREE), ("gcbc", GCBC_TREE)])
def test_every_ogbench_parameter_lands_once_in_its_own_place(load_bench, name, tree):
    bench = load_bench("bench_lockstep")
    config = agent_class(name).default_config().replace(actor_hidden=(8, 8), value_hidden=(8, 8))
    agent = make_agent(name, config, 2, 2)
    saved = _saved(tree, target=agent.target_group is not None)
    views = agent.layout.unpack(bench.flat_row(agent, saved, "init"))
    used = [bench.flax_name(name, spec.name) for spec in agent.layout.specs]
    assert sorted(used) == sorted(tree)  # every OGBench parameter, each once, with its shape (flat_row checks it)
    numbers = {path: float(number) for number, path in enumerate(tree)}
    for spec, path in zip(agent.layout.specs, used, strict=True):
        assert (views[spec.name] == numbers[path]).all(), (spec.name, path)
    if name == "hiql":  # a few places read off by hand
        assert (views["value/v/1/ln_scale"] == numbers["modules_value/value_net/LayerNorm_1/scale"]).all()
        assert (views["goal_rep/phi/2/w"] == numbers["modules_goal_rep/layers_0/Dense_2/kernel"]).all()
        assert (views["actor/high/mean/b"] == numbers["modules_high_actor/mean_net/bias"]).all()
        target = agent.target_layout.unpack(bench.flat_row(agent, saved, "init", agent.target_layout, target=True))
        assert (target["value/v/0/b"] == 1000 + numbers["modules_value/value_net/Dense_0/bias"]).all()


def test_a_shape_that_differs_is_refused(load_bench):
    bench = load_bench("bench_lockstep")
    agent = make_agent("gcbc", agent_class("gcbc").default_config().replace(actor_hidden=(8, 8)), 2, 2)
    saved = _saved({**GCBC_TREE, "modules_actor/mean_net/kernel": (8, 3)}, target=False)
    with pytest.raises(ValueError, match="actor/pi/mean/w"):
        bench.flat_row(agent, saved, "init")
