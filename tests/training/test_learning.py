"""Real learning, end to end: GCIVL on a generated pointmaze-medium dataset beats the same policy untrained."""

from __future__ import annotations

import pytest

from gcrl_hpo.agents.gcivl import GCIVL
from gcrl_hpo.agents.registry import make_agent
from gcrl_hpo.data.generation import generate_dataset
from gcrl_hpo.data.loading import load_offline_data
from gcrl_hpo.evaluation import evaluate_members
from gcrl_hpo.training.train import Member, MemberTrainer

NAME = "pointmaze-medium-navigate-v0"


@pytest.mark.slow
def test_trained_gcivl_clearly_beats_untrained(tmp_path):
    generate_dataset(NAME, episodes=40, dataset_dir=tmp_path, seed=0)
    data = load_offline_data(NAME, dataset_dir=tmp_path, download=False)
    config = GCIVL.default_config().replace(actor_hidden=(64, 64), value_hidden=(64, 64), batch_size=256)
    agent = make_agent("gcivl", config, data.train.obs_dim, data.train.action_dim)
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
