"""Does bfloat16 training learn like float32? The learning check of issue 11, measured in one sitting.

On a generated ``pointmaze-medium-navigate-v0`` dataset (150 training episodes, seed 3) it trains GCIVL (α 10) and
GCIQL (α 3) at 256×2, B 256, η 3e-4 for 15,000 steps, 4 seeds as batched members, once per precision; evaluates
every member on the 5 tasks × 10 episodes; computes the goal-discrimination and AWR-concentration diagnostics
(tables 2 and 3) on the validation split; and prints the per-seed table with the checks:

* mean success within 0.1 of float32's, mean final goal distance within 1.0;
* every table-2 diagnostic (FR-AUC, gap, MRR) of the bfloat16 mean within the float32 seed spread (min–max over seeds,
  widened by the bfloat16 spread's half width — i.e. the two seed ranges overlap).

Each (agent, precision) run can run in its own process (``--run gcivl bfloat16``), writing a JSON under ``--out``;
``--report`` reads them all. With no ``--run`` and no ``--report`` it runs everything in turn, then reports.
Run: ``.venv/bin/python bench/bench_precision.py [--steps 15000] [--out bench/.precision]``.

Chance spread: ``--perturb 1e-6 --perturb-seed N`` scales the initial parameters by ``1 + 1e-6·N(0, 1)`` (generator
seed N) and stores the run as ``<precision>-perturbed-sN``; several float32 controls give the distribution of how far
a 4-seed mean moves from the unperturbed float32 run by chaos alone, and ``--report`` places every bfloat16 run in it.
GCIQL's bfloat16 runs its critic Q in bfloat16. Runs stored as ``bfloat16-bf16critic[-emulated]`` (the
``--gciql-critic bfloat16`` experiment) are the same computation, and the report reads them as GCIQL's bfloat16 run;
a GCIQL ``bfloat16`` run that records ``"gciql_critic": "float32"`` (the float32 critic of numerics revision 1) is
reported beside it, not checked.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import statistics
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).parent))
from precision_spread import mean, report_spread  # noqa: E402

if TYPE_CHECKING:
    from gcrl_hpo.agents.base import Agent
    from gcrl_hpo.agents.config import AgentConfig
    from gcrl_hpo.data.dataset import GoalDataset
    from gcrl_hpo.training.train import MemberTrainer

DATASET = "pointmaze-medium-navigate-v0"
AGENTS = {"gcivl": 10.0, "gciql": 3.0}
PRECISIONS = ("float32", "bfloat16")
TABLE2 = ("fr_auc", "gap", "mrr")
TABLE3 = ("ess", "top5", "saturation")


def ensure_dataset(dataset_dir: Path, episodes: int, seed: int) -> None:
    from gcrl_hpo.data.generation import generate_dataset

    if (dataset_dir / f"{DATASET}.npz").exists() and (dataset_dir / f"{DATASET}-val.npz").exists():
        return
    print(f"generating {DATASET}: {episodes} episodes, seed {seed} → {dataset_dir}", flush=True)
    generate_dataset(DATASET, episodes, dataset_dir, seed=seed)


def precision_tag(precision: str, args: argparse.Namespace) -> str:
    """The stored name of a run: ``float32``, ``bfloat16-emulated``, ``float32-perturbed-s1``, …"""
    tag = precision + ("-emulated" if args.emulate else "")
    return tag + (f"-perturbed-s{args.perturb_seed}" if args.perturb else "")


def run_one(agent_name: str, precision: str, args: argparse.Namespace) -> dict:
    """Train, evaluate and diagnose ``args.seeds`` members of one agent in one precision."""
    import torch

    from gcrl_hpo.data.loading import load_offline_data

    if args.emulate and precision != "bfloat16":
        raise SystemExit("--emulate emulates bfloat16: use it with `--run AGENT bfloat16`")
    alpha = AGENTS[agent_name]
    data = load_offline_data(DATASET, str(args.dataset_dir))
    hidden = tuple(int(d) for d in args.hidden.split(","))
    agent, config, trainer = _make_trainer(agent_name, precision, alpha, hidden, data.train, args)
    tag = precision_tag(precision, args)
    train_seconds = _train(trainer, f"{agent_name} {tag}", args.steps, args.emulate)
    scores = _evaluate(agent, config, trainer, data.val, alpha, args)
    return {
        "agent": agent_name,
        "precision": tag,
        "perturb": args.perturb,
        "perturb_seed": args.perturb_seed if args.perturb else None,
        "gciql_critic": "bfloat16" if agent_name == "gciql" and precision == "bfloat16" else "float32",
        "torch_threads": torch.get_num_threads(),
        "alpha": alpha,
        "learning_rate": args.learning_rate,
        "hidden": list(hidden),
        "batch_size": args.batch_size,
        "steps": args.steps,
        "train_seconds": train_seconds,
        "diverged_at": trainer.state.diverged_at.tolist(),
        **scores,
    }


def _make_trainer(
    agent_name: str,
    precision: str,
    alpha: float,
    hidden: tuple[int, ...],
    train: GoalDataset,
    args: argparse.Namespace,
) -> tuple[Agent, AgentConfig, MemberTrainer]:
    """The agent (AWR temperature ``alpha``), its config and a trainer of ``args.seeds`` members on ``train`` in
    ``precision``; with ``args.perturb``, the initial (float32 master) parameters moved by a relative
    ``args.perturb`` (the control)."""
    import torch

    from gcrl_hpo.agents.registry import agent_class, make_agent
    from gcrl_hpo.training.train import Member, MemberTrainer

    config = (
        agent_class(agent_name)
        .default_config()
        .replace(actor_hidden=hidden, value_hidden=hidden, batch_size=args.batch_size, awr_temperature=alpha)
    )
    agent = make_agent(agent_name, config, train.obs_dim, train.action_dim)
    members = [Member(seed, seed, args.learning_rate, alpha) for seed in range(args.seeds)]
    trainer = MemberTrainer(agent, train, members, precision=precision, compile=args.compile)
    if args.perturb:
        generator = torch.Generator().manual_seed(args.perturb_seed)
        noise = torch.randn(trainer.state.params.shape, generator=generator)
        trainer.state.params.mul_(1 + args.perturb * noise)
    return agent, config, trainer


def _train(trainer: MemberTrainer, label: str, steps: int, emulate: bool) -> float:
    """Runs ``steps`` update steps (with ``emulate``, under bfloat16 emulation), printing the rate and the members'
    losses every ``max(1, steps // 10)`` steps; returns the seconds they took."""
    from gcrl_hpo.agents.nn import emulated_bfloat16

    emulation = emulated_bfloat16 if emulate else contextlib.nullcontext
    start = time.perf_counter()
    report_every = max(1, steps // 10)
    for step in range(1, steps + 1):
        with emulation():
            info = trainer.step()
        if step % report_every == 0:
            rate = step / (time.perf_counter() - start)
            loss = ", ".join(f"{v:.3g}" for v in info["loss"].tolist())
            print(f"  {label}: step {step}/{steps} ({rate:.1f} steps/s), loss {loss}", flush=True)
    return time.perf_counter() - start


def _evaluate(
    agent: Agent, config: AgentConfig, trainer: MemberTrainer, val: GoalDataset, alpha: float, args: argparse.Namespace
) -> dict:
    """Every member evaluated on the tasks (``args.episodes`` per task) and diagnosed on the validation split ``val``
    at AWR temperature ``alpha``: the run's ``success``, ``final_distance`` (per member), ``r_dist`` and
    ``diagnostics`` fields."""
    import torch

    from gcrl_hpo.evaluation import evaluate_members
    from gcrl_hpo.training.diagnostic_probe import DiagnosticBatches, maze_xy_dims
    from gcrl_hpo.training.diagnostics import compute_diagnostics

    params = trainer.state.params
    evaluation = evaluate_members(
        agent, params, DATASET, episodes_per_task=args.episodes, seed=0, active=trainer.state.active
    )
    probe = DiagnosticBatches.build(val, config.sampling, seed=0, xy_dims=maze_xy_dims(DATASET))
    diagnostics = compute_diagnostics(agent, params, probe, torch.tensor([alpha] * args.seeds), w_max=config.w_max)
    return {
        "success": evaluation.success.tolist(),
        "final_distance": evaluation.final_distance.reshape(args.seeds, -1).mean(axis=1).tolist(),
        "r_dist": evaluation.r_dist.tolist(),
        "diagnostics": {name: [float(v) for v in diagnostics.scalars[name]] for name in (*TABLE2, *TABLE3)},
    }


def _order(tag: str) -> tuple:
    """Table order: float32, the bfloat16 runs, then the perturbed float32 controls (by seed)."""
    perturbed = "-perturbed" in tag
    return (tag.startswith("float32") and perturbed, not tag.startswith("float32"), perturbed, len(tag), tag)


#: The stored names of a bfloat16 run, preferred first: real bfloat16, then its emulation; GCIQL's runs of the
#: ``--gciql-critic bfloat16`` experiment (before 2026-12-18) compute what its bfloat16 computes now.
BFLOAT16_TAGS = ("bfloat16", "bfloat16-emulated", "bfloat16-bf16critic", "bfloat16-bf16critic-emulated")


def _bfloat16_tag(agent: str, tags: list[str], runs: dict) -> str | None:
    """The run the issue's checks compare with float32: the first of :data:`BFLOAT16_TAGS` present that trained the
    shipped computation (for GCIQL a bfloat16 critic, recorded as ``"gciql_critic": "bfloat16"``; a run recording
    ``float32`` or nothing trained the float32 critic shipped before 2026-12-18)."""
    for tag in BFLOAT16_TAGS:
        if tag in tags and (agent != "gciql" or runs[agent, tag].get("gciql_critic") == "bfloat16"):
            return tag
    return None


def report(out: Path) -> bool:
    """Print the per-seed table, the checks and the chance spread from the JSONs in ``out``; True if every check
    passes."""
    runs = {(r["agent"], r["precision"]): r for r in (json.loads(p.read_text()) for p in sorted(out.glob("*.json")))}
    passed = True
    for agent in AGENTS:
        tags = sorted((t for a, t in runs if a == agent), key=_order)
        low = _bfloat16_tag(agent, tags, runs)
        if "float32" not in tags or low is None:
            missing = [p for p in PRECISIONS if p not in tags and not (p == "bfloat16" and low)]
            print(f"{agent}: missing runs ({', '.join(missing)})" + (f"; present: {', '.join(tags)}" if tags else ""))
            passed = False
            if "float32" not in tags:
                continue
        width = max(17, *(len(t) for t in tags))
        _report_table(agent, tags, runs, width)
        if low:
            passed &= _report_checks(runs[agent, "float32"], runs[agent, low], low)
        report_spread(agent, tags, runs, width)
        _report_seeds(agent, tags, runs, width)
    return passed


def _report_table(agent: str, tags: list[str], runs: dict, width: int) -> None:
    """The per-seed table of ``agent``'s runs: success, final distance and the table-2 and table-3 diagnostics, each
    run's mean, training time and divergences."""
    columns = ("success", "final_distance", *TABLE2, *TABLE3)
    f32 = runs[agent, "float32"]
    setting = f", η {f32['learning_rate']:g}" if "learning_rate" in f32 else ""  # older runs: η 3e-4
    print(f"\n{agent} (α {AGENTS[agent]:g}{setting}), {f32['steps']} steps")
    print(f"{'precision':{width}} {'seed':>4} " + " ".join(f"{c[:10]:>10}" for c in columns))
    for tag in tags:
        run = runs[agent, tag]
        values = {c: run[c] if c in run else run["diagnostics"][c] for c in columns}
        for seed in range(len(run["success"])):
            print(f"{tag:{width}} {seed:>4} " + " ".join(f"{values[c][seed]:10.3f}" for c in columns))
        print(f"{tag:{width}} {'mean':>4} " + " ".join(f"{mean(values[c]):10.3f}" for c in columns))
        print(f"{'':{width}} {'':>4} training {run['train_seconds']:.0f} s, diverged {run['diverged_at']}")


def _report_checks(f32: dict, b16: dict, low: str) -> bool:
    """Prints the issue's checks of the bfloat16 run ``b16`` (stored as ``low``) against ``f32``: the Δ of mean
    success and mean final distance, and every table-2 diagnostic's seed ranges overlapping; True if all pass."""
    print(f"  the issue's checks, float32 vs {low}:")
    d_success = abs(mean(b16["success"]) - mean(f32["success"]))
    d_dist = abs(mean(b16["final_distance"]) - mean(f32["final_distance"]))
    checks = [
        (f"|Δ mean success| {d_success:.3f} ≤ 0.1", d_success <= 0.1),
        (f"|Δ mean final distance| {d_dist:.2f} ≤ 1.0", d_dist <= 1.0),
    ]
    for name in TABLE2:
        a, b = f32["diagnostics"][name], b16["diagnostics"][name]
        overlap = min(a) <= max(b) and min(b) <= max(a)
        checks.append(
            (
                f"{name}: float32 seeds [{min(a):.3f}, {max(a):.3f}], bfloat16 [{min(b):.3f}, {max(b):.3f}] overlap",
                overlap,
            )
        )
    passed = True
    for text, ok in checks:
        print(f"  {'PASS' if ok else 'FAIL'}  {text}")
        passed &= ok
    return passed


#: The issue's learning check compares two 4-seed means.
CHECK_SEEDS = 4
CHECK_TOLERANCE = {"success": 0.1, "final_distance": 1.0}


def permutation_p(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation p-value of ``mean(b) − mean(a)``: the share of all relabellings of the pooled values
    into groups of the same sizes whose |difference of means| is at least the observed one."""
    pooled, n = [*a, *b], len(a)
    observed = abs(mean(b) - mean(a))
    total = sum(pooled)
    count = splits = 0
    for group in itertools.combinations(range(len(pooled)), n):
        first = sum(pooled[i] for i in group)
        difference = abs((total - first) / len(b) - first / n)
        count += difference >= observed - 1e-12
        splits += 1
    return count / splits


def within_split_spread(values: list[float], k: int = CHECK_SEEDS) -> list[float]:
    """|mean of k seeds − mean of k others| over every split of ``values`` (≥ 2k seeds of one run) into two disjoint
    groups of k: how far two k-seed means of the *same* precision fall apart by the choice of seeds alone."""
    out = []
    for first in itertools.combinations(range(len(values)), k):
        rest = [i for i in range(len(values)) if i not in first]
        for second in itertools.combinations(rest, k):
            if first < second:  # each unordered pair of groups once
                out.append(abs(mean([values[i] for i in first]) - mean([values[i] for i in second])))
    return out


def _report_seeds(agent: str, tags: list[str], runs: dict, width: int) -> None:
    """With ≥ 2·4 seeds per run: the issue's 4-seed check on each block of 4 seeds, the chance spread of that check
    from float32's own seeds, and an exact permutation test of every run against float32 over all its seeds."""
    f32 = runs[agent, "float32"]
    seeds = len(f32["success"])
    if seeds < 2 * CHECK_SEEDS:
        return
    print(f"\n  {agent}: {seeds} seeds per run")
    for column, tolerance in CHECK_TOLERANCE.items():
        spread = within_split_spread(f32[column])
        over = sum(d > tolerance for d in spread) / len(spread)
        print(
            f"    float32 vs float32, two disjoint {CHECK_SEEDS}-seed groups ({len(spread)} splits): |Δ mean {column}| "
            f"median {statistics.median(spread):.3f}, max {max(spread):.3f}; > {tolerance:g} in {over:.0%} of splits"
        )
    for tag in tags:
        run = runs[agent, tag]
        if tag == "float32" or len(run["success"]) != seeds:
            continue
        for column, tolerance in CHECK_TOLERANCE.items():
            a, b = f32[column], run[column]
            blocks = []
            for start in range(0, seeds - CHECK_SEEDS + 1, CHECK_SEEDS):
                d = mean(b[start : start + CHECK_SEEDS]) - mean(a[start : start + CHECK_SEEDS])
                verdict = "pass" if abs(d) <= tolerance else "FAIL"
                blocks.append(f"seeds {start}–{start + CHECK_SEEDS - 1} {d:+.3f} ({verdict})")
            difference = mean(b) - mean(a)
            se = (statistics.variance(a) / len(a) + statistics.variance(b) / len(b)) ** 0.5
            correlation = statistics.correlation(a, b) if statistics.pstdev(a) and statistics.pstdev(b) else 0.0
            print(
                f"    {tag:{width}} {column}: {'; '.join(blocks)}; all {seeds}: Δ {difference:+.3f} ± {se:.3f} (se), "
                f"permutation p {permutation_p(a, b):.3f}; per-seed correlation with float32 {correlation:+.2f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset-dir", type=Path, default=Path("bench/.precision/data"))
    parser.add_argument("--out", type=Path, default=Path("bench/.precision"))
    parser.add_argument("--steps", type=int, default=15000)
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per task (5 tasks)")
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--compile", action="store_true")
    parser.add_argument(
        "--perturb",
        type=float,
        default=0.0,
        help="control run: scale the initial parameters by 1 + PERTURB·N(0, 1) (e.g. 1e-6, far below bfloat16's "
        "2⁻⁹) and store it as '<precision>-perturbed-s<PERTURB_SEED>': how far seed means move by chance alone",
    )
    parser.add_argument(
        "--perturb-seed", type=int, default=12345, help="generator seed of --perturb's N(0, 1) (one control per seed)"
    )
    parser.add_argument(
        "--emulate",
        action="store_true",
        help="with `--run gciql|gcivl bfloat16`: bfloat16's roundings on float32 kernels (gcrl_hpo.agents.nn."
        "emulated_bfloat16), for CPUs with no bfloat16 matrix path (AVX2), where real bfloat16 is ~6x slower; stored "
        "as '<tag>-emulated'",
    )
    parser.add_argument("--run", nargs=2, metavar=("AGENT", "PRECISION"), help="one run, written to --out")
    parser.add_argument("--report", action="store_true", help="only print the table from --out")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.report:
        raise SystemExit(0 if report(args.out) else 1)
    ensure_dataset(args.dataset_dir, episodes=150, seed=3)
    pairs = [tuple(args.run)] if args.run else [(a, p) for a in AGENTS for p in PRECISIONS]
    for agent, precision in pairs:
        result = run_one(agent, precision, args)
        (args.out / f"{agent}-{result['precision']}.json").write_text(json.dumps(result, indent=1))
        print(
            f"{agent} {result['precision']}: mean success {mean(result['success']):.3f}, "
            f"final distance {mean(result['final_distance']):.2f}, {result['train_seconds']:.0f} s",
            flush=True,
        )
    if not args.run:
        raise SystemExit(0 if report(args.out) else 1)


if __name__ == "__main__":
    main()
