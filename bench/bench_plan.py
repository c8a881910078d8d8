"""``gcrl-hpo plan`` against reality, and the paper's 16 landscapes projected on this machine, in one run.

1. A small real landscape: a pointmaze-medium-navigate dataset generated into a temporary folder with OGBench's
   environment and oracle, GCIVL with 64×64 networks, 8 configurations × 2 seeds × 2 phases of a few hundred steps,
   8 members per worker batch. :func:`~gcrl_hpo.orchestration.plan.plan_landscape` measures and projects it; then
   :func:`~gcrl_hpo.orchestration.runner.run_landscape` runs it for real on a temporary SQLite storage. Printed:
   projected
   vs measured training (the batches' stored ``train_seconds``), evaluation (``eval_seconds``) and total wall time,
   and projected ÷ measured. Aim: within 25 %.
2. The 16 paper specs (``studies/paper/*/*.toml``: 4 agents × 4 datasets, 64 configs × 5 seeds × 4 phases, 320
   members per worker) planned for **this CPU** (there is no GPU here), with one worker. The OGBench datasets are not
   on this machine, so the update steps run on synthetic data of each env's observation/action sizes
   (``synthetic_data=True``); the specs' ``compile = true`` is not measured (compiling the 512-wide nets costs
   minutes per agent on this CPU), so these are eager rates; 4 members are timed for 2 steps per agent and size,
   measurements shared across specs with the same agent and sizes (:class:`MeasurementCache`).

Both parts use one torch thread by default (``--threads``): on a small machine shared with other work, OpenMP threads
that wait for a descheduled sibling make every step several times slower at random moments, which no short
measurement can predict; the plan and the run always use the same setting.

``--load N`` starts N busy processes beside the plan and the run of each small landscape: the same loaded machine for
both.

Run: ``.venv/bin/python bench/bench_plan.py [--steps 300,600] [--threads 1] [--load 0] [--skip-paper] [--skip-real]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parent.parent

SPEC = {
    "name": "benchplan",
    "agent": "gcivl",
    "dataset": "pointmaze-medium-navigate-v0",
    "seeds": 2,
    "design": {"size": 8},
    "evaluation": {"episodes_per_task": 1, "max_episode_steps": 200},
    "agent_config": {"actor_hidden": [64, 64], "value_hidden": [64, 64], "batch_size": 256},
    "worker": {"members_per_worker": 8},
    "diagnostics": {"batches": 2, "batch_size": 128, "negatives": 63},
}


def measured_times(storage_url: str, spec) -> tuple[float, float]:
    """(Σ training seconds, Σ evaluation seconds) over the worker batches, from the storage (a batch's trials share
    its timings)."""
    import optuna

    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import TrialAttr

    storage = open_storage(storage_url)
    batches = {}
    for phase in range(1, spec.num_phases + 1):
        for trial in optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials():
            if trial.state == optuna.trial.TrialState.COMPLETE:
                attrs = trial.user_attrs
                train, evaluation = attrs[TrialAttr.TRAIN_SECONDS][0], attrs[TrialAttr.EVAL_SECONDS][0]
                batches[(phase, attrs[TrialAttr.WORKER], train, evaluation)] = (train, evaluation)
    return sum(t for t, _ in batches.values()), sum(e for _, e in batches.values())


SHAPES = {
    "A": ({}, 1, "2 batches of 8 members per phase, 1 worker"),
    "B": (
        {
            "agent_config": {"actor_hidden": [32, 32], "value_hidden": [32, 32], "batch_size": 128},
            "worker": {"members_per_worker": 2},
        },
        2,
        "8 batches of 2 members per phase, 2 workers",
    ),
}


def projected_sums(plan) -> tuple[float, float]:
    """(Σ training seconds, Σ evaluation seconds) over the plan's worker batches (what the storage's timings sum: each
    worker builds its env lanes once, in its first evaluation)."""
    rate = plan.training.member_steps_per_s
    train = sum(m * (p.end_step - p.start_step) / rate for p in plan.phases for m in p.batches)
    evaluation = sum(plan.evaluation.seconds(m) for p in plan.phases for m in p.batches)
    return train, evaluation + plan.workers * plan.eval_setup_seconds


def where_the_rest_goes(storage_url: str, spec, run_start: float) -> tuple[float, float, int]:
    """(seconds from the run's start to its first claim, mean seconds per batch outside training and evaluation,
    batches), from the trials' claim and completion times."""
    import optuna

    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import TrialAttr

    storage = open_storage(storage_url)
    batches: dict[tuple, list[float]] = {}
    first = None
    for phase in range(1, spec.num_phases + 1):
        for trial in optuna.load_study(study_name=spec.study_name(phase), storage=storage).get_trials():
            if trial.state != optuna.trial.TrialState.COMPLETE:
                continue
            attrs = trial.user_attrs
            key = (phase, attrs[TrialAttr.WORKER], attrs[TrialAttr.TRAIN_SECONDS][0])
            started, done = trial.datetime_start.timestamp(), trial.datetime_complete.timestamp()
            first = started if first is None else min(first, started)
            span = batches.setdefault(
                key, [started, done, attrs[TrialAttr.TRAIN_SECONDS][0] + attrs[TrialAttr.EVAL_SECONDS][0]]
            )
            span[0], span[1] = min(span[0], started), max(span[1], done)
    rest = [done - started - busy for started, done, busy in batches.values()]
    return (first or run_start) - run_start, sum(rest) / max(1, len(rest)), len(rest)


@contextlib.contextmanager
def cpu_load(processes: int) -> Iterator[None]:
    """``processes`` busy processes beside the plan and the run (other work on a shared machine), stopped after."""
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: sum(i * i for i in range(10_000))"])
        for _ in range(processes)
    ]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def _small_spec(shape: str, steps: tuple[int, ...], episodes: int, root: Path):
    """The small landscape of ``shape`` on a dataset generated into ``root / "data"``; both printed."""
    from gcrl_hpo.data.generation import generate_dataset
    from gcrl_hpo.landscape.spec import spec_from_dict

    overrides, _, what = SHAPES[shape]
    start = time.perf_counter()
    generate_dataset(SPEC["dataset"], episodes=episodes, dataset_dir=root / "data")
    print(f"\nshape {shape}: generated {SPEC['dataset']} ({episodes} episodes) in {time.perf_counter() - start:.0f} s")
    spec = spec_from_dict({**SPEC, **overrides, "dataset_dir": str(root / "data"), "phases": {"steps": list(steps)}})
    hidden = spec.agent_config().actor_hidden
    print(
        f"shape {shape}: {spec.agent}, {hidden[0]}×{len(hidden)}, {spec.design.size} configs × {spec.seeds} seeds, "
        f"phases {list(steps)}, {what}, episodes of {spec.evaluation.max_episode_steps} steps"
    )
    return spec


def _plan_and_run(shape: str, spec, workers: int, root: Path, load: int) -> tuple:
    """(plan, storage URL, run wall seconds, run start time) of planning, then running, ``spec`` beside ``load`` busy
    processes."""
    from gcrl_hpo.orchestration.plan import plan_landscape
    from gcrl_hpo.orchestration.runner import run_landscape

    with cpu_load(load):
        if load:
            print(f"shape {shape}: {load} busy processes beside the plan and the run")
        start = time.perf_counter()
        plan = plan_landscape(spec, workers=workers, measure_seconds=2.0)
        planned = time.perf_counter() - start
        print(
            f"plan took {planned:.1f} s (measured {plan.measure_seconds:.1f} s): "
            f"{plan.training.member_steps_per_s:,.0f} member-steps/s at M = {plan.training.members}, "
            f"{plan.evaluation.env_steps_per_s(plan.batch_members):,.0f} env steps/s for a batch of "
            f"{plan.batch_members}"
        )
        url = f"sqlite:///{root / 'storage' / 'gcrl_hpo.db'}"
        start, started_at = time.perf_counter(), time.time()
        run_landscape(spec, url, str(root / "storage" / "artifacts"), workers=workers)
        wall = time.perf_counter() - start
    return plan, url, wall, started_at


def _print_comparison(shape: str, plan, url: str, spec, wall: float) -> None:
    """Projected against measured training, evaluation and total wall time, and their ratio."""
    from gcrl_hpo.orchestration.plan import format_seconds

    train, evaluation = measured_times(url, spec)
    projected_train, projected_eval = projected_sums(plan)
    print(f"\n{'shape ' + shape:30} {'projected':>10} {'measured':>10} {'proj÷meas':>10}")
    for label, projected, measured in (
        ("training (Σ batches)", projected_train, train),
        ("evaluation (Σ batches)", projected_eval, evaluation),
        ("total (run_landscape wall)", plan.total_seconds, wall),
    ):
        ratio = projected / measured
        print(f"{label:30} {format_seconds(projected):>10} {format_seconds(measured):>10} {ratio:10.2f}")


def real_landscape(shape: str, steps: tuple[int, ...], episodes: int, load: int = 0) -> None:
    """Plan, then run, the small landscape of ``shape`` in a temporary folder; print the projection against the run."""
    _, workers, _ = SHAPES[shape]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        spec = _small_spec(shape, steps, episodes, root)
        plan, url, wall, started_at = _plan_and_run(shape, spec, workers, root, load)
        to_first_claim, rest_per_batch, n_batches = where_the_rest_goes(url, spec, started_at)
        print(
            f"measured: {to_first_claim:.1f} s from the run's start to the first claim; {rest_per_batch:.2f} s per "
            f"batch (of {n_batches}) outside training and evaluation"
        )
        _print_comparison(shape, plan, url, spec, wall)


def _paper_plan(path: Path, cache):
    """The plan of the paper spec at ``path`` for one CPU worker: synthetic data, eager, 4 members for 2 steps."""
    from gcrl_hpo.landscape.spec import load_spec
    from gcrl_hpo.orchestration.plan import plan_landscape

    return plan_landscape(
        load_spec(path),
        device="cpu",
        workers=1,
        compile=False,
        synthetic_data=True,
        measure_steps=2,
        measure_seconds=0.0,
        measure_members=4,
        cache=cache,
    )


def _paper_row(plan, hours: list[float]) -> str:
    """One paper landscape's row: its member-steps, rates, hours (training, evaluation, diagnostics, total) and
    worker memory."""
    from gcrl_hpo.orchestration.plan import format_bytes

    return (
        f"{plan.agent:6} {plan.dataset:28} {plan.member_steps:14,} {plan.training.member_steps_per_s:9.2f} "
        f"{plan.evaluation.env_steps_per_s(plan.batch_members):8,.0f} {hours[0]:10,.0f} {hours[1]:10,.0f} "
        f"{hours[2]:10,.0f} {hours[3]:11,.0f} {format_bytes(plan.memory.worker_bytes):>10}"
    )


def _print_paper_totals(member_steps: int, totals: list[float], seconds: float) -> None:
    """The paper landscapes' summed member-steps and hours, and the total in years of this machine."""
    print(
        f"{'total':35} {member_steps:14,} {'':9} {'':8} {totals[0]:10,.0f} {totals[1]:10,.0f} {totals[2]:10,.0f} "
        f"{totals[3]:11,.0f}"
    )
    print(
        f"= {totals[3]:,.0f} CPU-hours ≈ {totals[3] / 24 / 365:,.1f} years of this {os.cpu_count()}-CPU machine for "
        f"all 16 (a CPU projection: the specs are meant for a GPU); planned in {seconds:.0f} s"
    )


def paper_landscapes() -> None:
    """Plan every paper spec for one worker on this CPU; print a row each and the totals."""
    from gcrl_hpo.orchestration.plan import MeasurementCache

    paths = sorted((ROOT / "studies" / "paper").glob("*/*.toml"))
    print(
        f"\nthe paper's {len(paths)} landscapes, projected for ONE worker on THIS CPU (no GPU here; the specs say "
        "cuda): synthetic data of each env's sizes (the OGBench files are not here), eager steps (the specs' "
        "compile = true not measured), 4 members timed for 2 steps per agent and size, scaled per member"
    )
    cache = MeasurementCache()
    header = (
        f"{'agent':6} {'dataset':28} {'member-steps':>14} {'m-steps/s':>9} {'env st/s':>8} {'training':>10} "
        f"{'evaluation':>10} {'diagnost.':>10} {'total h':>11} {'worker mem':>10}"
    )
    print(header)
    totals = [0.0, 0.0, 0.0, 0.0]
    member_steps = 0
    start = time.perf_counter()
    for path in paths:
        plan = _paper_plan(path, cache)
        hours = [plan.train_seconds / 3600, plan.eval_seconds / 3600, plan.diagnostics_seconds / 3600]
        hours.append(plan.total_seconds / 3600)
        totals = [a + b for a, b in zip(totals, hours, strict=True)]
        member_steps += plan.member_steps
        print(_paper_row(plan, hours))
        sys.stdout.flush()
    _print_paper_totals(member_steps, totals, time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", default="300,600", help="phase end steps of the small landscape")
    parser.add_argument("--episodes", type=int, default=10, help="generated training episodes")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--shapes", default="A,B", help="which small landscapes to plan and run (A, B)")
    parser.add_argument("--skip-paper", action="store_true")
    parser.add_argument("--load", type=int, default=0, help="busy processes beside the plan and the run (0: none)")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads for the plan and the run (0: torch's default)"
    )
    args = parser.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    print(
        f"torch threads: {torch.get_num_threads()} of {os.cpu_count()} CPUs (on a shared, busy machine more threads "
        "stall each other: the plan and the run use the same setting)"
    )
    if not args.skip_real:
        for shape in args.shapes.split(","):
            real_landscape(shape.strip(), tuple(int(s) for s in args.steps.split(",")), args.episodes, args.load)
    if not args.skip_paper:
        paper_landscapes()


if __name__ == "__main__":
    main()
