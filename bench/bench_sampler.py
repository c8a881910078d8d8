"""Throughput of ``MemberBatchSampler.sample`` against a plain NumPy gather of the same indices.

Run as ``.venv/bin/python bench/bench_sampler.py``. Synthetic dataset: 1000 episodes of 1001 stored states
(1,000,000 valid transitions), obs_dim 29, act_dim 8. For each M at B = 1024 it reports sampled transitions per
second (``M · B`` per call) of ``sample()`` (index generation + torch gather on the CPU) and of a plain NumPy
fancy-index gather of the *same* precomputed index arrays (no index generation), their ratio (goal ≥ 0.5), and the
split of ``sample()`` into index generation and gather.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from gcrl_hpo.data.dataset import GoalDataset
from gcrl_hpo.data.goal_sampling import GoalSamplingConfig
from gcrl_hpo.data.sampler import MemberBatchSampler


def synthetic_dataset(episodes: int = 1000, states_per_episode: int = 1001, obs_dim: int = 29, act_dim: int = 8):
    """Compact OGBench-style dataset with random float32 observations and actions."""
    rng = np.random.default_rng(0)
    n = episodes * states_per_episode
    observations = rng.standard_normal((n, obs_dim), dtype=np.float32)
    actions = rng.uniform(-1.0, 1.0, (n, act_dim)).astype(np.float32)
    last = np.arange(states_per_episode - 1, n, states_per_episode)
    terminals = np.zeros(n, np.float32)
    terminals[last] = 1.0
    terminals[last - 1] = 1.0
    valids = np.ones(n, np.float32)
    valids[last] = 0.0
    return GoalDataset(observations, actions, terminals, valids, source="synthetic")


def interleaved_timings(
    fns: Sequence[Callable[[], object]], min_time: float = 0.1, repeats: int = 7
) -> list[list[float]]:
    """Mean seconds per call of each function, ``repeats`` times: ``[repeat][fn]``.

    The functions take turns within every repeat (each runs for about ``min_time`` seconds), so a burst of load from
    other processes hits all of them alike and per-repeat ratios stay meaningful on a shared machine.
    """
    calls = []
    for fn in fns:
        fn()
        start, n = time.perf_counter(), 0
        while time.perf_counter() - start < 0.02:
            fn()
            n += 1
        calls.append(max(1, int(n * min_time / 0.02)))
    results = []
    for _ in range(repeats):
        row = []
        for fn, n in zip(fns, calls, strict=True):
            start = time.perf_counter()
            for _ in range(n):
                fn()
            row.append((time.perf_counter() - start) / n)
        results.append(row)
    return results


def plain_numpy_gather(ds: GoalDataset, i: np.ndarray, jv: np.ndarray, ja: np.ndarray) -> dict[str, np.ndarray]:
    """The baseline: NumPy fancy indexing of precomputed ``[M, B]`` indices, plus rewards and masks."""
    obs = ds.observations
    success = (jv == i).astype(np.float32)
    return {
        "observations": obs[i],
        "actions": ds.actions[i],
        "next_observations": obs[i + 1],
        "value_goals": obs[jv],
        "actor_goals": obs[ja],
        "rewards": success - 1.0,
        "masks": 1.0 - success,
    }


def time_members(
    ds: GoalDataset, config: GoalSamplingConfig, m: int, b: int, repeats: int, device: str
) -> tuple[float, float, float, float, float]:
    """Median seconds per call of ``sample()``, its index stage, its gather stage, the plain NumPy gather, and the
    median over repeats of the per-repeat ratio (plain time ÷ sample time)."""
    sampler = MemberBatchSampler(ds, config, list(range(m)), device=device)
    sync = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    # A pool of distinct index sets (each from sample_indices' machinery), cycled so that neither the baseline nor the
    # gather stage re-reads rows that are still hot in the CPU cache from the previous call.
    # _draw_indices / _gather are the sampler's private stages, used only to split the time of sample().
    pool = [sampler._draw_indices(b, None) for _ in range(max(4, 256 // m))]
    cursor = itertools.count()

    def run_sample() -> None:
        sampler.sample(b)
        sync()

    def run_index() -> None:
        sampler._draw_indices(b, None)

    def run_gather() -> None:
        sampler._gather(pool[next(cursor) % len(pool)])
        sync()

    def run_plain() -> None:
        idx = pool[next(cursor) % len(pool)]
        plain_numpy_gather(ds, idx[0], idx[2], idx[3])

    rows = interleaved_timings([run_sample, run_index, run_gather, run_plain], repeats=repeats)
    medians = [statistics.median(col) for col in zip(*rows, strict=True)]
    ratio = statistics.median(row[3] / row[0] for row in rows)
    return medians[0], medians[1], medians[2], medians[3], ratio


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[1, 64])
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    ds = synthetic_dataset()
    config = GoalSamplingConfig()
    b = args.batch_size
    print(
        f"dataset: {ds.num_states:,} states, {ds.num_transitions:,} transitions, "
        f"obs {ds.obs_dim}, act {ds.action_dim}; B = {b}; device {args.device}; "
        f"torch {torch.__version__} ({torch.get_num_threads()} threads), "
        f"numpy {np.__version__}"
    )
    header = (
        f"{'M':>4} {'B':>5} {'sampler tr/s':>14} {'plain tr/s':>14} {'ratio':>6} "
        f"{'index ms':>9} {'gather ms':>10} {'sample ms':>10} {'plain ms':>9}"
    )
    print(header)
    print("-" * len(header))
    for m in args.members:
        t_sample, t_index, t_gather, t_plain, ratio = time_members(ds, config, m, b, args.repeats, args.device)
        n = m * b
        print(
            f"{m:>4} {b:>5} {n / t_sample:>14,.0f} {n / t_plain:>14,.0f} {ratio:>6.2f} "
            f"{t_index * 1e3:>9.3f} {t_gather * 1e3:>10.3f} {t_sample * 1e3:>10.3f} {t_plain * 1e3:>9.3f}"
        )
    print(
        "ratio = sampler transitions/s ÷ plain NumPy transitions/s (median of per-repeat ratios; goal ≥ 0.5); "
        "plain gathers precomputed indices (no index generation); index + gather ≈ sample ms."
    )


if __name__ == "__main__":
    main()
