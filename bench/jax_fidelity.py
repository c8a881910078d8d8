"""OGBench's own JAX agent trained and evaluated as OGBench's ``impls/main.py`` does: the learning reference of
``bench_fidelity.py``.

Runs under a scratch Python with ``jax flax optax distrax ml_collections ogbench`` (never gcrl-hpo's dependencies)
and imports OGBench's ``impls/`` from ``--impls``; imports neither torch nor gcrl_hpo. For each seed: OGBench's
default config of the agent with ``--hidden`` widths and ``--batch``, its dataset class (``GCDataset`` or
``HGCDataset``) on the dataset files in ``--dataset-dir`` (loaded offline), ``agent.update`` on sampled batches, and
at every ``--eval-steps`` step OGBench's ``evaluate`` on the 5 tasks (temperature 0). Prints one JSON line:
``{step: {"success": [per seed], "final_distance": [per seed], "<loss name>": [per seed]}}``, the means over tasks
and episodes; the final distance is the xy distance of the episode's last state to that episode's goal (OGBench's
step infos carry no goal, so a wrapper adds the env's ``cur_goal_xy`` to each; the goal is drawn with noise at every
reset, so the last episode's goal would be wrong for the others); each of the agent's
logged losses (``agent.update``'s info keys ending in ``loss``, e.g. ``value/value_loss``) is its mean over the
``--loss-window`` updates up to that step.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def with_goal_in_info(env):
    """``env`` with the episode's goal xy (``info["goal_xy"]``) in every step's info."""
    import gymnasium

    class GoalInInfo(gymnasium.Wrapper):
        def step(self, action):
            observation, reward, terminated, truncated, info = self.env.step(action)
            return (
                observation,
                reward,
                terminated,
                truncated,
                {**info, "goal_xy": np.array(self.env.unwrapped.cur_goal_xy)},
            )

    return GoalInInfo(env)


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impls", required=True)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--dataset", default="pointmaze-medium-navigate-v0")
    parser.add_argument("--dataset-dir", required=True)
    parser.add_argument("--seeds", default="0,1,2,3,4,5,6,7")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--eval-steps", default="2000,10000")
    parser.add_argument("--episodes", type=int, default=2, help="evaluation episodes per task")
    parser.add_argument("--loss-window", type=int, default=200, help="updates each logged loss is averaged over")
    return parser.parse_args()


def _config(module, batch: int, hidden: tuple[int, ...]):
    """OGBench's default config of the agent ``module`` with batch ``batch`` and ``hidden`` widths."""
    config = module.get_config()
    config.batch_size = batch
    for key in ("actor_hidden_dims", "value_hidden_dims"):
        if key in config:
            setattr(config, key, hidden)
    return config


def _evaluate(agent, env, config, episodes: int) -> tuple[float, float]:
    """(mean success over the 5 tasks, mean final xy distance to each episode's own goal) of OGBench's ``evaluate``."""
    from utils.evaluation import evaluate

    successes, distances = [], []
    for task_id in range(1, 6):
        stats, trajs, _ = evaluate(agent, env, task_id=task_id, config=config, num_eval_episodes=episodes)
        successes.append(float(np.mean(stats["success"])))
        for traj in trajs:
            goal = traj["info"][-1]["goal_xy"][:2]
            distances.append(float(np.linalg.norm(np.asarray(traj["next_observation"][-1])[:2] - goal)))
    return float(np.mean(successes)), float(np.mean(distances))


def _train_seed(
    module, agent_class, args: argparse.Namespace, seed: int, train, env, eval_steps: list[int]
) -> dict[int, dict[str, float]]:
    """One seed's ``{step: {<loss name>: window mean, "success": …, "final_distance": …}}`` at every eval step."""
    from utils.datasets import Dataset, GCDataset, HGCDataset

    np.random.seed(seed)
    config = _config(module, args.batch, tuple(int(h) for h in args.hidden.split(",")))
    dataset_class = {"GCDataset": GCDataset, "HGCDataset": HGCDataset}[config["dataset_class"]]
    dataset = dataset_class(Dataset.create(**train), config)
    example = dataset.sample(1)
    agent = agent_class.create(seed, example["observations"], example["actions"], config)
    out: dict[int, dict[str, float]] = {}
    window: list[dict[str, float]] = []
    for step in range(1, eval_steps[-1] + 1):
        agent, info = agent.update(dataset.sample(config["batch_size"]))
        if any(step + args.loss_window > s >= step for s in eval_steps):
            window.append({k: float(v) for k, v in info.items() if k.endswith("loss")})
        if step in eval_steps:
            out[step] = {name: float(np.mean([w[name] for w in window])) for name in window[0]}
            window = []
            out[step]["success"], out[step]["final_distance"] = _evaluate(agent, env, config, args.episodes)
    return out


def main() -> None:
    args = _parse_args()
    sys.path.insert(0, args.impls)
    import importlib

    import jax
    import ogbench

    module = importlib.import_module(f"agents.{args.agent}")
    agent_class = importlib.import_module("agents").agents[args.agent]
    eval_steps = [int(s) for s in args.eval_steps.split(",")]
    env, train, _ = ogbench.make_env_and_datasets(args.dataset, dataset_dir=args.dataset_dir, compact_dataset=False)
    env = with_goal_in_info(env)
    out: dict[int, dict[str, list[float]]] = {s: {} for s in eval_steps}
    for seed in (int(s) for s in args.seeds.split(",")):
        for step, values in _train_seed(module, agent_class, args, seed, train, env, eval_steps).items():
            for name, value in values.items():
                out[step].setdefault(name, []).append(value)
        jax.clear_caches()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
