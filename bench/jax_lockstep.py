"""OGBench's own JAX agent trained on recorded batches, with its parameters and per-step losses saved: the reference
side of ``bench_lockstep.py``.

Runs under a scratch Python with ``jax flax optax distrax ml_collections ogbench`` (never gcrl-hpo's dependencies)
and imports OGBench's ``impls/`` from ``--impls``; imports neither torch nor gcrl_hpo. For one ``--seed``: OGBench's
default config of ``--agent`` with ``--hidden`` widths, ``--batch`` and any ``--set key=value`` (e.g. ``--set
actor_loss=awr --set alpha=3.0``), its dataset class on the files in
``--dataset-dir``, ``agent.create(seed, …)``, then ``--steps`` calls of ``agent.update`` on batches drawn by that
dataset class. Writes one ``.npz`` (``--out``):

* ``init/<flax path>`` and ``final/<flax path>``: every parameter before the first and after the last update
  (``modules_value/value_net/Dense_0/kernel``, …);
* ``batch/<key>``: the batches, stacked ``[steps, B, …]`` (``float32``);
* ``info/<key>``: every scalar ``agent.update`` logged, ``[steps]``;
* with ``--eval-episodes`` > 0, ``eval/success`` and ``eval/final_distance`` ``[5, episodes]``: OGBench's
  ``evaluate`` of the final parameters on the dataset's 5 tasks (temperature 0; the distance is the xy distance of
  the episode's last state to its own goal, as in ``jax_fidelity.py``).
"""

from __future__ import annotations

import argparse
import ast
import sys

import numpy as np


def flat(tree, prefix: str) -> dict[str, np.ndarray]:
    """``{prefix/<path>: array}`` over a nested dict of arrays."""
    out: dict[str, np.ndarray] = {}
    for key, value in tree.items():
        name = f"{prefix}/{key}"
        if hasattr(value, "items"):
            out.update(flat(value, name))
        else:
            out[name] = np.asarray(value, dtype=np.float32)
    return out


def final_distance(trajectory) -> float:
    """The xy distance of an episode's last state to its own goal (``info["goal_xy"]``, from ``with_goal_in_info``)."""
    last = np.asarray(trajectory["next_observation"][-1])[:2]
    return float(np.linalg.norm(last - trajectory["info"][-1]["goal_xy"][:2]))


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impls", required=True)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--dataset", default="pointmaze-medium-navigate-v0")
    parser.add_argument("--dataset-dir", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--eval-episodes", type=int, default=0, help="evaluation episodes per task (0: none)")
    parser.add_argument("--set", action="append", default=[], help="key=value: a config entry (a Python literal)")
    parser.add_argument("--out", required=True)
    return parser.parse_args()


def _config(module, args: argparse.Namespace):
    """OGBench's default config of the agent ``module`` with ``--batch``, ``--hidden`` widths and every ``--set``."""
    hidden = tuple(int(h) for h in args.hidden.split(","))
    config = module.get_config()
    config.batch_size = args.batch
    for key in ("actor_hidden_dims", "value_hidden_dims"):
        if key in config:
            setattr(config, key, hidden)
    for entry in args.set:
        key, _, text = entry.partition("=")
        if key not in config:
            raise SystemExit(f"--set {entry}: {args.agent}'s config has no {key!r}")
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text
        setattr(config, key, value)
    return config


def _train(agent, dataset, config, steps: int) -> tuple[object, dict[str, np.ndarray]]:
    """``agent`` after ``steps`` updates on batches drawn from ``dataset``; the stacked batches and logged infos."""
    batches: dict[str, list[np.ndarray]] = {}
    infos: dict[str, list[float]] = {}
    for _ in range(steps):
        batch = dataset.sample(config["batch_size"])
        for key, value in batch.items():
            batches.setdefault(key, []).append(np.asarray(value, dtype=np.float32))
        agent, info = agent.update(batch)
        for key, value in info.items():
            infos.setdefault(key, []).append(float(value))
    out = {f"batch/{key}": np.stack(values) for key, values in batches.items()}
    out.update({f"info/{key}": np.asarray(values) for key, values in infos.items()})
    return agent, out


def _evaluate(agent, env, config, episodes: int) -> dict[str, np.ndarray]:
    """``eval/success`` and ``eval/final_distance`` ``[5, episodes]``: OGBench's ``evaluate`` on the 5 tasks."""
    from jax_fidelity import with_goal_in_info
    from utils.evaluation import evaluate

    env = with_goal_in_info(env)
    successes, distances = [], []
    for task_id in range(1, 6):
        _, trajs, _ = evaluate(agent, env, task_id=task_id, config=config, num_eval_episodes=episodes)
        successes.append([float(t["info"][-1]["success"]) for t in trajs])
        distances.append([final_distance(t) for t in trajs])
    return {"eval/success": np.asarray(successes), "eval/final_distance": np.asarray(distances)}


def main() -> None:
    args = _parse_args()
    sys.path.insert(0, args.impls)
    import importlib

    import ogbench
    from utils.datasets import Dataset, GCDataset, HGCDataset

    module = importlib.import_module(f"agents.{args.agent}")
    agent_class = importlib.import_module("agents").agents[args.agent]
    env, train, _ = ogbench.make_env_and_datasets(args.dataset, dataset_dir=args.dataset_dir, compact_dataset=False)
    np.random.seed(args.seed)
    config = _config(module, args)
    dataset_class = {"GCDataset": GCDataset, "HGCDataset": HGCDataset}[config["dataset_class"]]
    dataset = dataset_class(Dataset.create(**train), config)
    example = dataset.sample(1)
    agent = agent_class.create(args.seed, example["observations"], example["actions"], config)
    out = flat(agent.network.params, "init")
    agent, recorded = _train(agent, dataset, config, args.steps)
    out.update(flat(agent.network.params, "final"))
    out.update(recorded)
    if args.eval_episodes:
        out.update(_evaluate(agent, env, config, args.eval_episodes))
    np.savez(args.out, **out)


if __name__ == "__main__":
    main()
