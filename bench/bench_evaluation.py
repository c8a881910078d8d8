"""Env steps per second of batched member evaluation against a plain one-episode-at-a-time loop.

Run as ``MUJOCO_GL=egl .venv/bin/python bench/bench_evaluation.py``. For each environment (pointmaze-medium and
cube-single, with short time limits) and actor size ((256, 256) and OGBench's (512, 512, 512)), M = 8 randomly
initialised GCIVL members each run 5 tasks × ``--episodes`` episodes:

- ``batched f64``: :class:`gcrl_hpo.evaluation.RolloutEvaluator` (default float64 policy, batch-invariant), in-process,
  policy and env stepping one after the other (``overlap=False``);
- ``f64 overlap``: the same with the policy of one half of the episodes computed in a background thread while the
  other half's envs step (``overlap=True``, the default on machines with ≥ 2 CPUs);
- ``batched f32`` / ``f32 overlap``: the same with a float32 policy;
- ``plain``: one env, one episode after another, the float32 actor called with M = 1, B = 1 at every step.

Torch runs with ``--threads`` threads (default 1: the batches are small, and on a shared 2-core machine a 2-thread
call can wait milliseconds for a descheduled OpenMP thread). ``--workers N`` adds a batched run with N env worker
processes. Env building is excluded (a warm-up evaluation builds the lanes first; its setup time is printed).
Printed per row: env steps, seconds, env steps/s, the ratio to the plain loop, and the fraction of rollout time spent
waiting for policy inference (goal < 20 %); overlapped rows also give the policy's compute time as a fraction.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from gcrl_hpo.agents.gcivl import GCIVL  # noqa: E402
from gcrl_hpo.agents.registry import make_agent  # noqa: E402
from gcrl_hpo.data.loading import make_env  # noqa: E402
from gcrl_hpo.evaluation import RolloutEvaluator, episode_seeds  # noqa: E402

ENVS = {
    "pointmaze-medium-navigate-v0": dict(steps=500, max_envs=None),
    "cube-single-play-v0": dict(steps=100, max_envs=10),
    "antmaze-medium-navigate-v0": dict(steps=100, max_envs=40),
}
SIZES = ((256, 256), (512, 512, 512))


def plain_loop(agent, params: torch.Tensor, dataset: str, episodes: int, max_steps: int, seed: int) -> dict:
    """One env, one member and one episode at a time; float32 actor with M = 1, B = 1 per step."""
    env = make_env(dataset, max_episode_steps=max_steps)
    num_tasks = len(env.unwrapped.task_infos)
    sub = agent.layout.sub_layout("actor")
    actor = params[:, agent.layout.group_slice("actor")]
    env_steps, policy_s, env_s = 0, 0.0, 0.0
    start = time.perf_counter()
    with torch.no_grad():
        for m in range(params.shape[0]):
            views = sub.unpack(actor[m : m + 1])
            for task in range(1, num_tasks + 1):
                for e in range(episodes):
                    env_seed, global_seed, _ = episode_seeds(seed, task, e)
                    np.random.seed(global_seed)
                    t0 = time.perf_counter()
                    obs, info = env.reset(seed=env_seed, options=dict(task_id=task))
                    env_s += time.perf_counter() - t0
                    goal = torch.as_tensor(np.asarray(info["goal"], np.float32)).view(1, 1, -1)
                    finished = False
                    while not finished:
                        t0 = time.perf_counter()
                        o = torch.as_tensor(np.asarray(obs, np.float32)).view(1, 1, -1)
                        action = agent.actor_mean(views, o, goal).clamp(-1, 1)[0, 0].numpy()
                        t1 = time.perf_counter()
                        obs, _, terminated, truncated, _ = env.step(action)
                        env_s += time.perf_counter() - t1
                        policy_s += t1 - t0
                        env_steps += 1
                        finished = terminated or truncated
    env.close()
    return dict(steps=env_steps, seconds=time.perf_counter() - start, policy=policy_s, env=env_s)


def batched(evaluator: RolloutEvaluator, agent, params: torch.Tensor, episodes: int, seed: int) -> dict:
    result = evaluator.evaluate(agent, params, episodes, seed)
    return dict(
        steps=result.env_steps,
        seconds=result.total_seconds,
        policy=result.policy_wait_seconds,
        compute=result.policy_seconds,
        env=result.env_seconds,
        calls=result.policy_calls,
        overlapped=result.overlapped,
    )


def row(label: str, stats: dict, plain_rate: float | None) -> str:
    rate = stats["steps"] / stats["seconds"]
    ratio = f"{rate / plain_rate:6.2f}x" if plain_rate else "   1.00x"
    fraction = stats["policy"] / max(stats["policy"] + stats["env"], 1e-12)
    text = (
        f"  {label:<12} {stats['steps']:>7d} steps {stats['seconds']:7.2f} s {rate:9.0f} steps/s {ratio}"
        f"   policy {100 * fraction:5.1f} %"
    )
    if stats.get("overlapped"):
        text += f" (computing {100 * stats['compute'] / max(stats['seconds'], 1e-12):5.1f} % of the time, hidden)"
    return text


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=2, help="episodes per task and member (2: the paper's 10)")
    parser.add_argument("--workers", type=int, default=0, help="also time the batched f64 run with N workers")
    parser.add_argument("--envs", nargs="*", default=list(ENVS))
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (1: small policy batches; 0 keeps torch's default)"
    )
    return parser.parse_args()


def _env_sizes(dataset: str) -> tuple[int, int]:
    """(observation size, action size) of the dataset's env."""
    probe = make_env(dataset)
    obs_dim = int(np.prod(probe.observation_space.shape))
    act_dim = int(np.prod(probe.action_space.shape))
    probe.close()
    return obs_dim, act_dim


def _evaluators(dataset: str, spec: dict, workers: int) -> dict[str, RolloutEvaluator]:
    """The batched evaluators by row label: f64 and f32, each without and with overlap, and f64 with ``workers``
    env worker processes when ``workers`` > 0."""
    variants = [
        ("batched f64", torch.float64, 0, False),
        ("f64 overlap", torch.float64, 0, True),
        ("batched f32", torch.float32, 0, False),
        ("f32 overlap", torch.float32, 0, True),
    ]
    if workers:
        variants.append((f"f64 {workers} wkrs", torch.float64, workers, None))
    evaluators = {}
    for label, dtype, num_workers, overlap in variants:
        evaluators[label] = RolloutEvaluator(
            dataset,
            num_workers=num_workers,
            max_envs=spec["max_envs"],
            max_episode_steps=spec["steps"],
            policy_dtype=dtype,
            overlap=overlap,
        )
    return evaluators


def _time_actor(
    dataset: str,
    spec: dict,
    hidden: tuple[int, ...],
    evaluators: dict[str, RolloutEvaluator],
    sizes: tuple[int, int],
    members: int,
    episodes: int,
    seed: int,
) -> None:
    """Print the plain loop's row and every evaluator's row for randomly initialised members of actor ``hidden``
    (the first actor size also warms each evaluator up, building its lanes)."""
    config = GCIVL.default_config().replace(actor_hidden=hidden, value_hidden=(16, 16))
    agent = make_agent("gcivl", config, *sizes)
    params = agent.layout.init(list(range(members)))
    print(f" actor {hidden}:")
    plain = plain_loop(agent, params, dataset, episodes, spec["steps"], seed)
    plain_rate = plain["steps"] / plain["seconds"]
    print(row("plain", plain, None))
    for label, evaluator in evaluators.items():
        if hidden == SIZES[0]:
            warm = evaluator.evaluate(agent, params, episodes, seed + 1)
            print(f"  ({label}: warm-up built lanes in {warm.setup_seconds:.2f} s)")
        stats = batched(evaluator, agent, params, episodes, seed)
        print(row(label, stats, plain_rate) + f"   {stats['calls']} policy calls")


def main() -> None:
    args = _parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} CPUs")
    seed = 0
    for dataset in args.envs:
        spec = ENVS[dataset]
        sizes = _env_sizes(dataset)
        evaluators = _evaluators(dataset, spec, args.workers)
        print(
            f"\n{dataset}: M={args.members} x 5 tasks x {args.episodes} episode(s), time limit {spec['steps']}, "
            f"lanes {spec['max_envs'] or 'all'}"
        )
        for hidden in SIZES:
            _time_actor(dataset, spec, hidden, evaluators, sizes, args.members, args.episodes, seed)
        for evaluator in evaluators.values():
            evaluator.close()


if __name__ == "__main__":
    main()
