"""How cheaply does ``gcrl-hpo tune`` (TPE + successive halving) find what the full Sobol grid finds? Issue 13.

On a generated ``pointmaze-medium-navigate-v0`` dataset (150 training episodes, seed 3; ``bench/.precision/data`` is
reused when another run generated it there) it trains, once, a GCIVL landscape whose whole 16-configuration
scrambled-Sobol design (η ∈ [1e-5, 1e-2] log, α ∈ [0, 20]) runs through every phase (``run_landscape``), and keeps it
stored. Then, for each tuner seed k, it runs the same spec (same phases, seeds, evaluation, networks) with
``[tuning] sampler = "tpe", promotion = "halving", trials = 8, reduction = 2, sampler_seed = k`` (``tune``), asking
configurations in batches of 4 (``members_per_worker`` = 4 × seeds), each in its own storage file.

Measured:

* grid best: the best configuration of the grid's last phase (``pick_best``: mean success, ties by R_dist), its value
  and its seed standard deviation (sample sd over the seeds, ddof 1); the target is value − sd;
* the same with seed-mean R_dist as the criterion (see the settings below for why);
* per tuner seed: its COMPLETE trials of every phase in completion order (``datetime_complete``), each costing
  seeds × (end_step − start_step) member-steps of its phase, as a fraction of the grid's
  16 × seeds × last end step; the fraction at the first COMPLETE trial *of the last phase* whose value reaches the
  target (or "not reached"), the tuner's total fraction, and its final incumbent (``pick_best`` of its last phase);
* the median and min–max of those over tuner seeds, and the wall seconds of the grid and of every tuner.

Two things the comparison inherits from the code, said here so the table is read right: the grid's phase i+1 starts
every configuration from phase i's *best* checkpoint (the paper's lineage) while halving continues each promoted
configuration from its *own* checkpoints; and TPE proposes at random until max(2, min(10, trials // 2)) trials are
COMPLETE (``tuning.make_sampler``), while a tuner asks a whole batch before any of it completes, so with the defaults
(8 trials in batches of 4) the first batch of 4 is random and the second is TPE's model (``--batch-configs 0`` asks
all 8 at once: wholly random). The grid's best is the maximum of 16 noisy estimates (10 episodes per seed, 2 seeds),
so it is biased upwards; the target (best − its seed sd) is what the issue asks for, not a debiased one.

Settings (defaults) and the measurements behind them, on a 2-core AMD EPYC (AVX2) machine: GCIVL 64×64, B 256, 2
seeds, phases [2500, 5000, 7500], evaluation 5 tasks × 2 episodes of up to 1000 steps (OGBench's episode length) —
the grid is 240,000 member-steps and took 2354 s beside other work. At these settings success spreads: the grid's
last phase ranges 0–0.35 over the 16 configurations (12/16 above 0), its best 0.350 ± 0.071 (config 10), so the
success target 0.279 is met by 2 of the grid's own 16 last-phase configurations. An earlier default (B 128, phases
[1500, 3000, 4500], episodes capped at 400 steps) left success at 0 in every last-phase configuration, which made the
success criterion trivially met; episodes capped at 400 steps cut off most successes on pointmaze-medium, and
``tests/training/test_learning.py`` already learns at B 256 with full episodes. R_dist (the normalised goal-distance
return,
the ranking's tie-breaker) is reported as a second criterion; at this size it is highest for configurations that
barely move from their start (η ≈ 1e-5), so it is not a measure of learning here. ``--pilot`` trains only the grid
and prints its per-configuration success and R_dist, to check the spread before the tuners are spent on it;
``--tuners-only`` trains only the tuners (e.g. in a second process while the grid trains; tuners of other seeds can
run in parallel processes, ``--tuner-seeds 0,2,4`` and ``--tuner-seeds 1,3``); ``--sampler random`` gives the
random-search baseline under the same halving.

Measured (2026-12-17, this machine, the defaults; 5 tuner seeds each; "reached" = a last-phase trial with success
≥ 0.279; fractions of the grid's 240,000 member-steps):

* TPE, 8 trials (8/4/2, total 0.292): reached in 2/5 seeds, at 0.271 and 0.292; final incumbent success median
  0.25 [0.20, 0.40];
* random search, 8 trials (same first batch as TPE, same halving): reached in 1/5, at 0.292; incumbent median 0.20
  [0.00, 0.35];
* TPE, 16 trials (16/8/4, total 0.583): reached in 4/5, at a median 0.521 [0.521, 0.542]; incumbent median 0.30
  [0.25, 0.35], every one at η 3.5e-4–2.9e-3 and α ≤ 2.0.

Everything goes under ``--out`` (default ``bench/.tuning``), one folder per settings tag: ``grid.db`` (+ artifacts),
``tune-<sampler>-t<trials>-r<reduction>-b<batch>-s<k>.db`` (+ artifacts) and ``wall.json`` (wall seconds of every
run, measured when it ran; a stored run is reused, not retrained, and its recorded seconds are reported). ``--report``
only prints the table.

Run: ``nice -n 10 env OMP_NUM_THREADS=1 .venv/bin/python bench/bench_tuning.py [--tuner-seeds 0,1,2,3,4]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from tuning_results import (  # noqa: E402
    METRICS,
    grid_summary,
    is_complete,
    load_wall,
    score,
    storage_urls,
    tuner_stem,
    tuner_summary,
)

DATASET = "pointmaze-medium-navigate-v0"
SHARED_DATA = Path("bench/.precision/data")


def ensure_dataset(dataset_dir: Path, episodes: int = 150, seed: int = 3) -> Path:
    from gcrl_hpo.data.generation import generate_dataset

    for folder in (dataset_dir, SHARED_DATA):
        if (folder / f"{DATASET}.npz").exists() and (folder / f"{DATASET}-val.npz").exists():
            return folder
    print(f"generating {DATASET}: {episodes} episodes, seed {seed} → {dataset_dir}", flush=True)
    generate_dataset(DATASET, episodes, dataset_dir, seed=seed)
    return dataset_dir


def settings_tag(args: argparse.Namespace) -> str:
    steps = "-".join(str(s) for s in args.steps)
    return (
        f"h{args.hidden.replace(',', 'x')}-b{args.batch_size}-s{args.seeds}-t{steps}-e{args.episodes}"
        f"-m{args.max_episode_steps}"
    )


def spec_dict(args: argparse.Namespace, dataset_dir: Path, name: str) -> dict:
    hidden = [int(d) for d in args.hidden.split(",")]
    return {
        "name": name,
        "agent": "gcivl",
        "dataset": DATASET,
        "dataset_dir": str(dataset_dir.resolve()),
        "seeds": args.seeds,
        "device": "cpu",
        "search_space": {
            "learning_rate": {"low": 1e-5, "high": 1e-2, "log": True},
            "awr_temperature": {"low": 0.0, "high": 20.0, "log": False},
        },
        "design": {"size": 16, "sobol_seed": 0},
        "phases": {"steps": list(args.steps)},
        "evaluation": {"episodes_per_task": args.episodes, "eval_seed": 0, "max_episode_steps": args.max_episode_steps},
        "agent_config": {"actor_hidden": hidden, "value_hidden": hidden, "batch_size": args.batch_size},
        "worker": {"members_per_worker": args.seeds * 16, "snapshot_seconds": 0},
        "diagnostics": {"batches": 1, "batch_size": 64, "negative_goals": "cross"},
        "checkpoints": {"keep": "all"},
    }


def tuner_dict(args: argparse.Namespace, dataset_dir: Path, seed: int) -> dict:
    data = spec_dict(args, dataset_dir, f"bench-tune-s{seed}")
    data["tuning"] = {
        "sampler": args.sampler,
        "trials": args.trials,
        "promotion": "halving",
        "reduction": args.reduction,
        "sampler_seed": seed,
    }
    data["worker"]["members_per_worker"] = args.seeds * (args.batch_configs or args.trials)
    return data


def _progress(label: str):
    from gcrl_hpo.orchestration.events import PhaseOpened, StatusChanged, TrialsProposed

    def on_event(event) -> None:
        if isinstance(event, StatusChanged):
            status = event.status
            print(
                f"  {label}: phase {status.phase} {status.configs_done}/{status.design_size} configurations"
                + (" — finished" if event.finished else ""),
                flush=True,
            )
        elif isinstance(event, (TrialsProposed, PhaseOpened)):
            print(f"  {label}: {event}", flush=True)

    return on_event


def _record_wall(folder: Path, key: str, seconds: float) -> None:
    """Add ``key`` to ``wall.json`` under a file lock (tuners of other seeds may run in parallel processes)."""
    import fcntl

    with open(folder / "wall.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        wall = load_wall(folder)
        wall[key] = seconds
        (folder / "wall.json").write_text(json.dumps(wall, indent=1))


def run_grid(args: argparse.Namespace, dataset_dir: Path, folder: Path) -> None:
    from gcrl_hpo.landscape.spec import spec_from_dict
    from gcrl_hpo.orchestration.runner import run_landscape

    storage, artifacts = storage_urls(folder, "grid")
    if is_complete(storage, "bench-grid"):
        print(f"grid: stored in {folder}/grid.db (reused)", flush=True)
        return
    spec = spec_from_dict(spec_dict(args, dataset_dir, "bench-grid"))
    print(f"grid: 16 configurations × {args.seeds} seeds, phases {args.steps} → {folder}/grid.db", flush=True)
    start = time.perf_counter()
    run_landscape(spec, storage, artifacts, on_event=_progress("grid"))
    _record_wall(folder, "grid", time.perf_counter() - start)


def run_tuner(args: argparse.Namespace, dataset_dir: Path, folder: Path, seed: int) -> None:
    from gcrl_hpo.landscape.spec import spec_from_dict
    from gcrl_hpo.orchestration.tuning import tune

    stem = tuner_stem(args, seed)
    storage, artifacts = storage_urls(folder, stem)
    if is_complete(storage, f"bench-tune-s{seed}"):
        print(f"tuner s{seed}: stored in {folder}/{stem}.db (reused)", flush=True)
        return
    spec = spec_from_dict(tuner_dict(args, dataset_dir, seed))
    print(
        f"tuner s{seed}: {args.sampler}, {args.trials} trials in batches of {args.batch_configs or args.trials}, "
        f"halving ÷{args.reduction} → {folder}/{stem}.db",
        flush=True,
    )
    start = time.perf_counter()
    tune(spec, storage, artifacts, on_event=_progress(f"tuner s{seed}"))
    _record_wall(folder, stem, time.perf_counter() - start)


def _spread(values: list[float]) -> str:
    if not values:
        return "—"
    return f"{statistics.median(values):.3f} [{min(values):.3f}, {max(values):.3f}]"


def _config(params: dict) -> str:
    return f"η {params['learning_rate']:.2e}, α {params['awr_temperature']:.2f}"


def _print_grid(grid: dict, wall: dict) -> None:
    """The grid's per-phase values by config index, its best per criterion with the target, and its cost."""
    for metric in METRICS:
        for phase, rows in enumerate(grid["phases"], start=1):
            values = [score(t, metric) for _, t in rows]
            print(
                f"grid phase {phase} {metric:>7} by config index: {' '.join(f'{v:.2f}' for v in values)} "
                f"(min {min(values):.2f}, median {statistics.median(values):.2f}, max {max(values):.2f}"
                + (f", {sum(v > 0 for v in values)}/{len(values)} above 0)" if metric == "success" else ")")
            )
    for metric in METRICS:
        best = grid[metric]
        print(
            f"grid best {metric} (last phase): {best['value']:.3f} ± {best['sd']:.3f} (seed sd), config "
            f"{best['config']} ({_config(best['params'])}); target ≥ {best['value'] - best['sd']:.3f}"
        )
    print(f"grid: {grid['total_member_steps']:,} member-steps; wall {wall.get('grid', float('nan')):.0f} s")


def _tuner_row(args: argparse.Namespace, result: dict, wall: dict) -> str:
    """One tuner seed's row of the table: reached, fractions, incumbent, trials per phase, wall seconds."""
    seed = result["seed"]
    at = f"{result['fraction_at_reach']:.3f}" if result["reached"] else "—"
    return (
        f"{seed:>4} {'yes' if result['reached'] else 'no':>7} {at:>10} {result['total_fraction']:>10.3f} "
        f"{result['incumbent_value']:>7.3f} ± {result['incumbent_sd']:.3f} "
        f"{'/'.join(map(str, result['trials_per_phase'])):>9} "
        f"{wall.get(tuner_stem(args, seed), float('nan')):>7.0f}"
    )


def _tuner_table(args: argparse.Namespace, folder: Path, grid: dict, metric: str, wall: dict) -> list[dict]:
    """Print the tuners' table for ``metric`` (one row per tuner seed); the summaries of the tuners that ran."""
    target = grid[metric]["value"] - grid[metric]["sd"]
    print(
        f"\ntuner: {args.sampler} + halving, {args.trials} trials in batches of "
        f"{args.batch_configs or args.trials}, reduction {args.reduction}; criterion {metric} ≥ "
        f"{target:.3f}; fractions of the grid's {grid['total_member_steps']:,} member-steps"
    )
    print(
        f"{'seed':>4} {'reached':>7} {'frac@reach':>10} {'total frac':>10} {'incumbent':>15} {'trials':>9} "
        f"{'wall s':>7}"
    )
    results = []
    for seed in args.tuner_seeds:
        result = tuner_summary(args, folder, seed, metric, target, grid["total_member_steps"])
        if result is None:
            print(f"{seed:>4} {'(not run / incomplete)':>40}")
            continue
        results.append(result)
        print(_tuner_row(args, result, wall))
    return results


def _print_spread(results: list[dict], metric: str) -> None:
    """How many tuner seeds reached the target, and the median [min, max] of their fractions and incumbents."""
    reached = [r["fraction_at_reach"] for r in results if r["reached"]]
    print(f"  reached in {len(reached)}/{len(results)} tuner seeds")
    print(f"  fraction at reach (reached seeds): median [min, max] {_spread(reached)}")
    print(f"  total fraction:                    median [min, max] {_spread([r['total_fraction'] for r in results])}")
    print(f"  final incumbent {metric}: median [min, max] {_spread([r['incumbent_value'] for r in results])}")


def _print_walls(args: argparse.Namespace, wall: dict, results: list[dict]) -> None:
    """The tuners' wall seconds against the grid's, then each tuner's incumbent configuration."""
    tuner_walls = [wall[tuner_stem(args, s)] for s in args.tuner_seeds if tuner_stem(args, s) in wall]
    if tuner_walls and "grid" in wall:
        print(
            f"\nwall: grid {wall['grid']:.0f} s; tuner median {statistics.median(tuner_walls):.0f} s "
            f"[{min(tuner_walls):.0f}, {max(tuner_walls):.0f}] = {statistics.median(tuner_walls) / wall['grid']:.2f} "
            "of the grid's"
        )
    for result in results:
        print(f"  s{result['seed']} incumbent: {_config(result['incumbent_params'])}")


def report(args: argparse.Namespace, folder: Path) -> None:
    """Print the grid's values and best, then (unless ``--pilot``) each criterion's tuner table and the walls; the
    incumbents listed last are those of the last criterion's table."""
    grid = grid_summary(folder)
    wall = load_wall(folder)
    print(f"\nsettings {folder.name}")
    _print_grid(grid, wall)
    if args.pilot:
        return
    results: list[dict] = []
    for metric in METRICS:
        results = _tuner_table(args, folder, grid, metric, wall)
        if results:
            _print_spread(results, metric)
    _print_walls(args, wall, results)


def main() -> None:
    from gcrl_hpo.landscape.spec import TUNING_SAMPLERS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset-dir", type=Path, default=Path("bench/.tuning/data"))
    parser.add_argument("--out", type=Path, default=Path("bench/.tuning"))
    parser.add_argument("--steps", type=lambda s: [int(x) for x in s.split(",")], default=[2500, 5000, 7500])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--hidden", default="64,64")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=2, help="evaluation episodes per task (5 tasks)")
    parser.add_argument("--max-episode-steps", type=int, default=1000)
    parser.add_argument("--sampler", default="tpe", choices=TUNING_SAMPLERS)
    parser.add_argument("--trials", type=int, default=8, help="the tuner's phase-1 configurations")
    parser.add_argument("--reduction", type=int, default=2)
    parser.add_argument(
        "--batch-configs", type=int, default=4, help="configurations per proposal batch (0: all trials at once)"
    )
    parser.add_argument("--tuner-seeds", type=lambda s: [int(x) for x in s.split(",")], default=[0, 1, 2, 3, 4])
    parser.add_argument("--pilot", action="store_true", help="only the grid, and its per-configuration success")
    parser.add_argument(
        "--tuners-only", action="store_true", help="train only the tuners (the grid is trained by another process)"
    )
    parser.add_argument("--report", action="store_true", help="only print the table from what is stored")
    args = parser.parse_args()
    folder = args.out / settings_tag(args)
    folder.mkdir(parents=True, exist_ok=True)
    if not args.report:
        dataset_dir = ensure_dataset(args.dataset_dir)
        if not args.tuners_only:
            run_grid(args, dataset_dir, folder)
        if not args.pilot:
            for seed in args.tuner_seeds:
                run_tuner(args, dataset_dir, folder, seed)
    if is_complete(storage_urls(folder, "grid")[0], "bench-grid"):
        report(args, folder)
    else:
        print(f"the grid in {folder} is not complete yet: no report (run --report once it is)")


if __name__ == "__main__":
    main()
