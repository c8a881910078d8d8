"""The online SAC loop on OGBench's directional ant task: member independence, the loop's bookkeeping, learning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gcrl_hpo.agents.sac import SAC, SACConfig
from gcrl_hpo.expert_training.envs import AntDirectionEnv
from gcrl_hpo.expert_training.train_online import OnlineConfig, OnlineProgress, OnlineSACTrainer

TINY = SACConfig(actor_hidden=(16, 16), critic_hidden=(16, 16), batch_size=8)


def tiny_trainer(seeds, sac_config: SACConfig = TINY, **online) -> OnlineSACTrainer:
    config = OnlineConfig(
        **{
            "total_steps": 300,
            "seed_steps": 100,
            "eval_every": 150,
            "eval_episodes": 1,
            "log_every": 100,
            "max_episode_steps": 60,
            "resample_interval": 20,
            **online,
        }
    )
    return OnlineSACTrainer(SAC(sac_config, 29, 8), seeds, config)


def explicit_batch(members: int, seed: int = 0) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    shapes = {
        "observations": (29,),
        "actions": (8,),
        "rewards": (),
        "masks": (),
        "next_observations": (29,),
        "actor_noise": (8,),
        "next_actor_noise": (8,),
    }
    batch = {key: torch.randn(members, 8, *shape, generator=generator) for key, shape in shapes.items()}
    batch["actions"] = batch["actions"].tanh()
    batch["masks"] = (batch["masks"] > -1).float()
    return batch


def test_a_members_update_alone_equals_its_update_in_a_batch_of_three():
    three, alone = tiny_trainer([4, 5, 6]), tiny_trainer([5])
    torch.testing.assert_close(three.params[1:2], alone.params, rtol=0, atol=0)  # init depends on the seed only
    for step in range(3):
        batch = explicit_batch(3, seed=step)
        three.update(batch)
        alone.update({key: value[1:2] for key, value in batch.items()})
    torch.testing.assert_close(three.params[1:2], alone.params, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(three.target[1:2], alone.target, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(three.adam.exp_avg_sq[1:2], alone.adam.exp_avg_sq, rtol=1e-5, atol=1e-9)
    assert three.updates.tolist() == [3, 3, 3] and alone.updates.tolist() == [3]
    assert not torch.equal(three.params[0], three.params[1])


def test_a_non_finite_member_is_frozen_and_the_others_train():
    trainer = tiny_trainer([0, 1])
    before = trainer.params.clone()
    target_before = trainer.target.clone()
    batch = explicit_batch(2)
    batch["rewards"][0, 3] = float("nan")
    trainer.update(batch)
    assert trainer.diverged_at.tolist() == [0, -1] and trainer.updates.tolist() == [0, 1]
    assert torch.equal(trainer.params[0], before[0]) and torch.equal(trainer.target[0], target_before[0])
    assert not torch.equal(trainer.params[1], before[1])
    trainer.update(explicit_batch(2, seed=1))  # a frozen member stays frozen
    assert torch.equal(trainer.params[0], before[0]) and trainer.updates.tolist() == [0, 2]


def test_the_loop_seeds_updates_logs_evaluates_and_resets():
    trainer = tiny_trainer([0, 1])
    reports: list[OnlineProgress] = []
    numpy_state = np.random.get_state()
    result = trainer.train(reports.append, report_every=100)

    # The first update comes when the replay holds seed_steps transitions (OGBench's main_sac.py): steps 100 … 300.
    assert result.updates == 201 and trainer.updates.tolist() == [201, 201]
    assert [r.env_steps for r in reports] == [100, 200, 300] and [r.updates for r in reports] == [1, 101, 201]
    assert reports[-1].recent_return is not None and reports[-1].eval_returns is not None
    assert all(r.env_steps_per_second > 0 for r in reports)
    curve = result.curves[0]
    assert [(p["env_steps"], p["updates"]) for p in curve["log"]] == [(100, 1), (200, 101), (300, 201)]
    assert [e["env_steps"] for e in curve["eval"]] == [150, 300]
    assert set(curve["log"][-1]) >= {"recent_return", "critic/loss", "actor/loss", "alpha/value", "actor/entropy"}
    assert result.final_eval_returns.shape == (2, 1) and result.best_index in (0, 1)
    assert np.array_equal(np.random.get_state()[1], numpy_state[1]), "the wrapper's draws must stay private"

    # The replay: 300 transitions per member; s' of a step is the next step's s except where an episode ended.
    replay = {key: value.numpy() for key, value in trainer.replay.fields.items()}
    assert trainer.replay.size == 300
    continues = np.all(replay["next_observations"][:, :-1] == replay["observations"][:, 1:], axis=-1)  # [M, 299]
    ends = ~continues
    assert ends.sum(axis=1).tolist() == [4, 4]  # 60-step episodes: ends after steps 60, 120, 180, 240
    assert np.all(replay["masks"] == 1.0), "a time-limit truncation is not a terminal"
    assert np.all(np.abs(replay["actions"]) <= 1.0)
    direction = replay["observations"][..., -2:]
    np.testing.assert_allclose(np.linalg.norm(direction, axis=-1), 1.0, rtol=1e-6)


def test_a_members_run_does_not_depend_on_the_members_beside_it():
    alone, pair = tiny_trainer([7], total_steps=130), tiny_trainer([3, 7], total_steps=130)
    alone.train()
    pair.train()
    for key, field in alone.replay.fields.items():
        np.testing.assert_allclose(pair.replay.fields[key][1].numpy(), field[0].numpy(), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(pair.params[1:2], alone.params, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(pair.params[0], pair.params[1])


def test_the_config_refuses_bad_values():
    with pytest.raises(ValueError, match="seed_steps"):
        OnlineConfig(total_steps=100, seed_steps=200)
    with pytest.raises(ValueError, match="eval_episodes"):
        OnlineConfig(eval_episodes=0)
    with pytest.raises(ValueError, match="observation 29"):
        OnlineSACTrainer(SAC(TINY, 27, 8), [0], OnlineConfig(total_steps=10, seed_steps=5))


def random_policy_returns(env: AntDirectionEnv, episodes: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    returns = np.zeros(episodes)
    for episode in range(episodes):
        env.reset()
        done = False
        while not done:
            _, reward, terminated, truncated = env.step(rng.uniform(-1, 1, 8))
            returns[episode] += reward
            done = terminated or truncated
    return returns


@pytest.mark.slow
def test_a_short_run_walks_along_the_direction_better_than_a_random_policy():
    """Tiny nets, a high learning rate, a fixed direction per 200-step episode and α started at 0.01 instead of 1 (so
    that a short run is about the reward rather than the entropy): after 6,000 steps the training episodes' xy return
    is well above a random policy's. Slow: each update is ~4 ms of Python-bound torch even this small."""
    sac = SACConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), batch_size=64, learning_rate=3e-3)
    trainer = tiny_trainer(
        [0],
        sac,
        total_steps=6000,
        seed_steps=500,
        eval_every=6000,
        eval_episodes=1,
        log_every=1000,
        max_episode_steps=200,
        resample_interval=200,
    )
    trainer.params[:, trainer.agent.layout.group_slice("alpha")] = math.log(0.01)
    result = trainer.train()
    random = random_policy_returns(AntDirectionEnv(np.random.SeedSequence(99), 200, 200), 10, seed=0)
    recent = [point["recent_return"] for point in result.curves[0]["log"]]  # last 10 training episodes' mean
    assert recent[-1] > random.mean() + 0.5, (recent, random)
