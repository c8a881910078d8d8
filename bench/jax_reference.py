"""OGBench's own JAX agents timed on synthetic batches: the reference beside which ``bench_agents.py`` times ours.

Runs under a *scratch* Python that has ``jax flax optax distrax ml_collections`` (never gcrl-hpo's dependencies) and
imports OGBench's ``impls/`` from ``--impls`` (a checkout of github.com/seohongpark/ogbench). It imports neither
torch nor gcrl_hpo. Every agent runs with OGBench's default config but for the batch size, the hidden widths and an
AWR actor (``actor_loss = 'awr'`` where the agent has the choice, as our bench's agents do), on a batch of the same
shapes as ours (observation 29, action 8, uniform goals and actions). Prints one JSON line: ``{agent: steps/s}``,
the best of ``--repeats`` timings of ``--steps`` jitted updates each (compilation is not timed).

    /tmp/jaxvenv/bin/python bench/jax_reference.py --impls /tmp/ogbench/impls --agents gcivl,gciql
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

OBS_DIM, ACTION_DIM = 29, 8
GOAL_KEYS = ("value_goals", "actor_goals", "low_actor_goals", "high_actor_goals", "high_actor_targets")


def synthetic_batch(batch_size: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Every key any OGBench agent reads, float32, rewards in {−1, 0} with masks to match."""
    rng = np.random.default_rng(seed)
    batch = {key: rng.normal(size=(batch_size, OBS_DIM)).astype(np.float32) for key in GOAL_KEYS}
    batch["observations"] = rng.normal(size=(batch_size, OBS_DIM)).astype(np.float32)
    batch["next_observations"] = rng.normal(size=(batch_size, OBS_DIM)).astype(np.float32)
    batch["actions"] = rng.uniform(-1, 1, (batch_size, ACTION_DIM)).astype(np.float32)
    success = (rng.uniform(size=batch_size) < 0.1).astype(np.float32)
    batch["masks"], batch["rewards"] = 1.0 - success, success - 1.0
    return batch


def time_agent(name: str, batch_size: int, hidden: tuple[int, ...], steps: int, repeats: int) -> float:
    import importlib

    import jax

    module = importlib.import_module(f"agents.{name}")
    agent_class = importlib.import_module("agents").agents[name]
    config = module.get_config()
    config.batch_size = batch_size
    for key in ("actor_hidden_dims", "value_hidden_dims"):
        if key in config:
            setattr(config, key, hidden)
    if "actor_loss" in config:
        config.actor_loss = "awr"
    batch = synthetic_batch(batch_size)
    agent = agent_class.create(0, batch["observations"], batch["actions"], config)
    for _ in range(2):  # compile, then one more
        agent, info = agent.update(batch)
    jax.block_until_ready(info)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            agent, info = agent.update(batch)
        jax.block_until_ready(info)
        best = min(best, (time.perf_counter() - start) / steps)
    return 1.0 / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impls", required=True, help="OGBench's impls/ folder")
    parser.add_argument("--agents", default="gcivl,gciql,qrl,crl")
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--hidden", default="512,512,512")
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sys.path.insert(0, args.impls)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    rates = {name: time_agent(name, args.batch, hidden, args.steps, args.repeats) for name in args.agents.split(",")}
    print(json.dumps(rates))


if __name__ == "__main__":
    main()
