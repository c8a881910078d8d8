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
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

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


def run_one(agent_name: str, precision: str, args: argparse.Namespace) -> dict:
    """Train, evaluate and diagnose ``args.seeds`` members of one agent in one precision."""
    import torch

    from gcrl_hpo.agents import agent_class, make_agent
    from gcrl_hpo.data.loading import load_offline_data
    from gcrl_hpo.diagnostics import DiagnosticBatches, compute_diagnostics, maze_xy_dims
    from gcrl_hpo.evaluation import evaluate_members
    from gcrl_hpo.train import Member, MemberTrainer

    alpha = AGENTS[agent_name]
    data = load_offline_data(DATASET, str(args.dataset_dir))
    hidden = tuple(int(d) for d in args.hidden.split(","))
    config = (
        agent_class(agent_name)
        .default_config()
        .replace(actor_hidden=hidden, value_hidden=hidden, batch_size=args.batch_size, awr_temperature=alpha)
    )
    agent = make_agent(agent_name, config, data.train.obs_dim, data.train.action_dim)
    members = [Member(seed, seed, args.learning_rate, alpha) for seed in range(args.seeds)]
    trainer = MemberTrainer(agent, data.train, members, precision=precision, compile=args.compile)
    if args.perturb:  # the control: float32 from initial parameters moved by a relative args.perturb
        generator = torch.Generator().manual_seed(12345)
        noise = torch.randn(trainer.state.params.shape, generator=generator)
        trainer.state.params.mul_(1 + args.perturb * noise)
    start = time.perf_counter()
    report_every = max(1, args.steps // 10)
    for step in range(1, args.steps + 1):
        info = trainer.step()
        if step % report_every == 0:
            rate = step / (time.perf_counter() - start)
            loss = ", ".join(f"{v:.3g}" for v in info["loss"].tolist())
            print(f"  {agent_name} {precision}: step {step}/{args.steps} ({rate:.1f} steps/s), loss {loss}", flush=True)
    train_seconds = time.perf_counter() - start
    evaluation = evaluate_members(
        agent, trainer.state.params, DATASET, episodes_per_task=args.episodes, seed=0, active=trainer.state.active
    )
    probe = DiagnosticBatches.build(data.val, config.sampling, seed=0, xy_dims=maze_xy_dims(DATASET))
    diagnostics = compute_diagnostics(
        agent, trainer.state.params, probe, torch.tensor([alpha] * args.seeds), w_max=config.w_max
    )
    return {
        "agent": agent_name,
        "precision": precision + ("-perturbed" if args.perturb else ""),
        "perturb": args.perturb,
        "alpha": alpha,
        "steps": args.steps,
        "train_seconds": train_seconds,
        "diverged_at": trainer.state.diverged_at.tolist(),
        "success": evaluation.success.tolist(),
        "final_distance": evaluation.final_distance.reshape(args.seeds, -1).mean(axis=1).tolist(),
        "r_dist": evaluation.r_dist.tolist(),
        "diagnostics": {name: [float(v) for v in diagnostics.scalars[name]] for name in (*TABLE2, *TABLE3)},
    }


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def report(out: Path) -> bool:
    """Print the per-seed table and the checks from the JSONs in ``out``; True if every check passes."""
    runs = {(r["agent"], r["precision"]): r for r in (json.loads(p.read_text()) for p in sorted(out.glob("*.json")))}
    passed = True
    columns = ("success", "final_distance", *TABLE2, *TABLE3)
    for agent in AGENTS:
        if not all((agent, p) in runs for p in PRECISIONS):
            print(f"{agent}: missing runs ({', '.join(p for p in PRECISIONS if (agent, p) not in runs)})")
            passed = False
            continue
        print(f"\n{agent} (α {AGENTS[agent]:g}), {runs[agent, 'float32']['steps']} steps")
        print(f"{'precision':17} {'seed':>4} " + " ".join(f"{c[:10]:>10}" for c in columns))
        control = (agent, "float32-perturbed") in runs
        for precision in (*PRECISIONS, "float32-perturbed") if control else PRECISIONS:
            run = runs[agent, precision]
            values = {c: run[c] if c in run else run["diagnostics"][c] for c in columns}
            for seed in range(len(run["success"])):
                print(f"{precision:17} {seed:>4} " + " ".join(f"{values[c][seed]:10.3f}" for c in columns))
            print(f"{precision:17} {'mean':>4} " + " ".join(f"{_mean(values[c]):10.3f}" for c in columns))
            print(f"{'':17} {'':>4} training {run['train_seconds']:.0f} s, diverged {run['diverged_at']}")
        f32, b16 = runs[agent, "float32"], runs[agent, "bfloat16"]
        d_success = abs(_mean(b16["success"]) - _mean(f32["success"]))
        d_dist = abs(_mean(b16["final_distance"]) - _mean(f32["final_distance"]))
        checks = [
            (f"|Δ mean success| {d_success:.3f} ≤ 0.1", d_success <= 0.1),
            (f"|Δ mean final distance| {d_dist:.2f} ≤ 1.0", d_dist <= 1.0),
        ]
        for name in TABLE2:
            a, b = f32["diagnostics"][name], b16["diagnostics"][name]
            overlap = min(a) <= max(b) and min(b) <= max(a)
            checks.append(
                (
                    f"{name}: float32 seeds [{min(a):.3f}, {max(a):.3f}], bfloat16 [{min(b):.3f}, {max(b):.3f}]"
                    " overlap",
                    overlap,
                )
            )
        for text, ok in checks:
            print(f"  {'PASS' if ok else 'FAIL'}  {text}")
            passed &= ok
        if control:
            ctl = runs[agent, "float32-perturbed"]
            print(
                f"  control (float32, initial parameters × (1 + {ctl['perturb']:g}·N(0, 1))): |Δ mean success| "
                f"{abs(_mean(ctl['success']) - _mean(f32['success'])):.3f}, |Δ mean final distance| "
                f"{abs(_mean(ctl['final_distance']) - _mean(f32['final_distance'])):.2f} — chance alone"
            )
    return passed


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
        "2⁻⁹) and store it as '<precision>-perturbed': how far seed means move from float32 by chance alone",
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
            f"{agent} {precision}: mean success {_mean(result['success']):.3f}, "
            f"final distance {_mean(result['final_distance']):.2f}, {result['train_seconds']:.0f} s",
            flush=True,
        )
    if not args.run:
        raise SystemExit(0 if report(args.out) else 1)


if __name__ == "__main__":
    main()
