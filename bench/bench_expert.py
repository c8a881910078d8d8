"""Throughput of the ant expert's online SAC and of antmaze generation, measured in this run.

1. SAC at OGBench's ant size ((256, 256) actor and critics, B 256, obs 29 / act 8) for M = 1 and M = K members
   (``--members``, default 4), each with torch's default threads and with one: batched updates/s (each updates
   every member) and member-updates/s; env steps/s of the acting + stepping part of the loop (one batched policy
   call, then every member's env); the loop's rate from both, and the projected time of OGBench's 400,000-step run
   (10,000 seed steps, 390,001 updates, 4 evaluations of 50 × 1,000-step episodes) for M members.
2. antmaze-medium-navigate generation with a randomly initialised (256, 256) ant expert, 1 vs 2 processes: steady
   env steps/s (between the first and the last episode, so process start-up is apart) and start-up seconds, and the
   projected time of the full dataset (1,000 + 100 episodes × 1,001 states).

Each measurement runs for a few seconds. Run: ``MUJOCO_GL=egl .venv/bin/python bench/bench_expert.py
[--members 4] [--seconds 3] [--device cuda]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from gcrl_hpo.agents.sac import SAC, SACConfig  # noqa: E402
from gcrl_hpo.expert.policy import save_expert  # noqa: E402
from gcrl_hpo.expert_training.train_online import OnlineConfig, OnlineSACTrainer  # noqa: E402

STEPS, SEED_STEPS, EVALS, EVAL_EPISODES, EPISODE = 400_000, 10_000, 4, 50, 1000
FULL_DATASET_STATES = 1100 * 1001


def timed(function, seconds: float) -> float:
    """Calls per second of ``function`` over about ``seconds`` (after two warm-up calls)."""
    function()
    function()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        function()
        calls += 1
    return calls / (time.perf_counter() - start)


def measure_sac(members: int, threads: int, seconds: float, device: str) -> dict:
    torch.set_num_threads(threads)
    config = OnlineConfig(total_steps=1000, seed_steps=500, eval_episodes=1)
    trainer = OnlineSACTrainer(SAC(SACConfig(), 29, 8), list(range(members)), config, device=device)
    obs = np.stack([env.reset() for env in trainer.envs])
    for _ in range(400):  # something to sample from
        actions = trainer.random_actions()
        next_obs = np.stack([env.step(a)[0] for env, a in zip(trainer.envs, actions, strict=True)])
        zeros = np.zeros(members)
        trainer.replay.add(
            observations=obs, actions=actions, rewards=zeros, masks=zeros + 1, next_observations=next_obs
        )
        obs = next_obs

    def update() -> None:
        trainer.update()
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    state = {"obs": obs}

    def act_and_step() -> None:
        actions = trainer.policy_actions(state["obs"], deterministic=False)
        for m, env in enumerate(trainer.envs):
            state["obs"][m], _, terminated, truncated = env.step(actions[m])
            if terminated or truncated:
                state["obs"][m] = env.reset()

    updates_per_s = timed(update, seconds)
    steps_per_s = timed(act_and_step, seconds)
    loop_step_s = 1 / updates_per_s + 1 / steps_per_s
    # Seed steps at the act + step rate (they skip the policy call: slightly pessimistic); evaluations: the same
    # lockstep act + step, 50 episodes of 1,000 steps, 4 times (100k, 200k, 300k, 400k).
    projected = (
        SEED_STEPS / steps_per_s + (STEPS - SEED_STEPS) * loop_step_s + EVALS * EVAL_EPISODES * EPISODE / steps_per_s
    )
    return {
        "members": members,
        "threads": threads,
        "updates_per_s": updates_per_s,
        "member_updates_per_s": members * updates_per_s,
        "steps_per_s": steps_per_s,
        "loop_steps_per_s": 1 / loop_step_s,
        "projected_h": projected / 3600,
    }


def random_expert(path: Path) -> None:
    config = SACConfig()
    agent = SAC(config, 29, 8)
    params = agent.layout.init([0])
    views = agent.actor_layout.unpack(params[:, agent.layout.group_slice("actor")])
    metadata = {"robot": "ant", "obs_dim": 29, "action_dim": 8, "sac_config": config.to_dict()}
    save_expert(path, {name: view[0].numpy() for name, view in views.items()}, metadata)


def measure_generation(processes: int, episodes: int, episode_steps: int, expert: Path) -> dict:
    from gcrl_hpo.data.generation import generate_dataset

    marks: list[tuple[float, int]] = []
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as directory:
        generate_dataset(
            "antmaze-medium-navigate-v0",
            episodes,
            directory,
            seed=0,
            max_episode_steps=episode_steps,
            expert=expert,
            processes=processes,
            progress=lambda done, total, steps: marks.append((time.perf_counter(), steps)),
        )
    total = time.perf_counter() - start
    # Steady rate: from the first finished episode of the last process to start to the end, i.e. excluding start-up.
    first = marks[processes - 1] if processes <= len(marks) else marks[0]
    steady = (marks[-1][1] - first[1]) / max(marks[-1][0] - first[0], 1e-9)
    startup = max(total - marks[-1][1] / steady, 0.0)
    return {
        "processes": processes,
        "states": marks[-1][1],
        "seconds": total,
        "steady_steps_per_s": steady,
        "startup_s": startup,
        "projected_min": (startup + FULL_DATASET_STATES / steady) / 60,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--members", type=int, default=4, help="K, the batched member count compared with 1")
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per SAC measurement")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    default_threads = torch.get_num_threads()
    print(f"SAC (256, 256), B 256 on {args.device}; torch default threads {default_threads}")
    header = "members threads  updates/s  member-updates/s  act+env steps/s  loop steps/s  projected 400k run"
    print(header)
    rows = []
    for threads in sorted({default_threads, 1}, reverse=True):
        for members in (1, args.members):
            row = measure_sac(members, threads, args.seconds, args.device)
            rows.append(row)
            print(
                f"{row['members']:>7} {row['threads']:>7} {row['updates_per_s']:>10.1f} "
                f"{row['member_updates_per_s']:>17.1f} {row['steps_per_s']:>16.0f} {row['loop_steps_per_s']:>13.1f} "
                f"{row['projected_h']:>15.2f} h"
            )
    for threads in sorted({default_threads, 1}, reverse=True):
        one, many = (r for r in rows if r["threads"] == threads)
        gain = many["member_updates_per_s"] / one["member_updates_per_s"]
        print(
            f"threads {threads}: K = {args.members} members give {gain:.2f}x the member-updates/s of 1; "
            f"K experts take {many['projected_h']:.2f} h together vs {args.members * one['projected_h']:.2f} h "
            f"one after another"
        )
    torch.set_num_threads(default_threads)

    print("\nantmaze-medium-navigate generation, random (256, 256) expert, 5 + 1 episodes x 400 states")
    print("processes  states  seconds  steady steps/s  start-up s  projected full dataset (1,100 x 1,001)")
    with tempfile.TemporaryDirectory() as directory:
        expert = Path(directory) / "ant.safetensors"
        random_expert(expert)
        results = [measure_generation(p, 5, 400, expert) for p in (1, 2)]
    for r in results:
        print(
            f"{r['processes']:>9} {r['states']:>7} {r['seconds']:>8.1f} {r['steady_steps_per_s']:>15.0f} "
            f"{r['startup_s']:>11.1f} {r['projected_min']:>12.1f} min"
        )
    print(f"2 processes: {results[1]['steady_steps_per_s'] / results[0]['steady_steps_per_s']:.2f}x the steady rate")


if __name__ == "__main__":
    main()
