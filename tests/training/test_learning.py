"""Real learning, end to end: GCIVL, HIQL and GCBC on a generated pointmaze-medium dataset beat the same policy
untrained."""

from __future__ import annotations

import pytest

from gcrl_hpo.agents.registry import agent_class, make_agent
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import evaluate_members
from gcrl_hpo.training.train import Member, MemberTrainer

NAME = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def pointmaze(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pointmaze")
    generate_dataset(NAME, episodes=40, dataset_dir=folder, seed=0)
    return load_offline_data(NAME, dataset_dir=folder, download=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gcivl", "hiql", "gcbc"])
def test_trained_agent_clearly_beats_untrained(pointmaze, name):
    data = pointmaze
    config = agent_class(name).default_config()
    config = config.replace(actor_hidden=(64, 64), value_hidden=(64, 64), batch_size=256)
    agent = make_agent(name, config, data.train.obs_dim, data.train.action_dim)
    # Two members apart in seed and α (GCBC ignores α).
    members = [
        Member(init_seed=s, data_seed=s, learning_rate=1e-3, awr_temperature=a) for s, a in [(0, 3.0), (1, 10.0)]
    ]
    trainer = MemberTrainer(agent, data.train, members)
    untrained = evaluate_members(agent, trainer.state.params.clone(), NAME, episodes_per_task=2, seed=0)
    trainer.train(2500)
    trained = evaluate_members(agent, trainer.state.params, NAME, episodes_per_task=2, seed=0)
    assert (trainer.state.diverged_at < 0).all()
    gain_success = float(trained.success.mean() - untrained.success.mean())
    gain_r_dist = float(trained.r_dist.mean() - untrained.r_dist.mean())
    # The untrained actor (μ ≈ 0) barely moves and never reaches a goal over its 20 episodes.
    assert gain_success >= 0.1 or gain_r_dist >= 0.05, (untrained.success, trained.success, trained.r_dist)
