"""Learning beside OGBench's own JAX agents, trained side by side on one generated dataset in one sitting.

For each agent (``--agents``, default ``hiql,gcbc``): OGBench's JAX agent (``bench/jax_fidelity.py`` under
``--jax-python``, one process, the seeds one after another) and ours (the seeds as members of one batched model,
float32, eager or ``--compile``), both at ``--hidden`` widths and batch ``--batch`` with OGBench's other defaults and
the agent's default η and α, trained on the same ``--dataset`` files (``pointmaze-medium-navigate-v0`` by default;
generated here with ``--episodes`` episodes and ``--generation-seed`` if ``--dataset-dir`` holds none) and evaluated
at each of ``--eval-steps`` on OGBench's 5 tasks, ``--eval-episodes`` episodes each, deterministic actions.

Prints, per agent and step, the seed mean ± std of the success rate and of the final goal distance (xy, last state
to goal) of both, their differences, and whether they are within the issue's tolerances (success 0.1, final distance
1.5); then each training loss of the agent (:data:`LOSSES`), averaged over the ``--loss-window`` updates up to that
step, with the relative difference of the seed means: a far less noisy comparison of the two learning curves than
the evaluations.

    .venv/bin/python bench/bench_fidelity.py --jax-python /tmp/jaxvenv/bin/python --ogbench-impls /tmp/ogbench/impls
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

DEFAULT_DATASET = "pointmaze-medium-navigate-v0"
TOLERANCE = {"success": 0.1, "final_distance": 1.5}
# Our logged loss → OGBench's name for the same quantity (``agent.update``'s info).
LOSSES = {
    "gcbc": {"actor/loss": "actor/actor_loss"},
    "gcivl": {"value/loss": "value/value_loss", "actor/loss": "actor/actor_loss"},
    "hiql": {
        "value/loss": "value/value_loss",
        "low_actor/loss": "low_actor/actor_loss",
        "high_actor/loss": "high_actor/actor_loss",
    },  # fmt: skip
}


def ours(agent_name: str, name: str, dataset_dir: Path, seeds: list[int], batch: int, hidden: tuple[int, ...],
         eval_steps: list[int], episodes: int, window: int, compile: bool) -> dict[int, dict[str, list]]:  # fmt: skip
    """Our agent's ``{step: {"success": [per seed], "final_distance": [per seed], <OGBench's loss name>: [per
    seed]}}``, the losses averaged over the ``window`` steps up to each step."""
    from gcrl_hpo.agents.registry import agent_class, make_agent
    from gcrl_hpo.data.loading import load_offline_data
    from gcrl_hpo.evaluation.rollout import evaluate_members
    from gcrl_hpo.training.train import Member, MemberTrainer

    data = load_offline_data(name, str(dataset_dir), download=False)
    config = agent_class(agent_name).default_config()
    config = config.replace(actor_hidden=hidden, value_hidden=hidden, batch_size=batch)
    agent = make_agent(agent_name, config, data.train.obs_dim, data.train.action_dim)
    members = [Member(s, s, config.learning_rate, config.awr_temperature) for s in seeds]
    trainer = MemberTrainer(agent, data.train, members, compile=compile)
    names = LOSSES.get(agent_name, {})
    out, done = {}, 0
    for step in eval_steps:
        logged: list[dict[str, list[float]]] = []

        def record(i: int, info: dict, start: int = done, end: int = step, logged: list = logged) -> None:
            if start + i > end - window:
                logged.append({name: info[name].tolist() for name in names})

        trainer.train(step - done, log_every=1, callback=record)
        done = step
        result = evaluate_members(agent, trainer.state.params, name, episodes_per_task=episodes, seed=0,
                                  active=trainer.state.active)  # fmt: skip
        final = np.asarray(result.final_distance, dtype=float)  # [M, tasks, episodes]
        out[step] = {
            "success": [float(v) for v in np.asarray(result.success).reshape(len(seeds), -1).mean(axis=1)],
            "final_distance": [float(v) for v in final.reshape(len(seeds), -1).mean(axis=1)],
            **{theirs: np.mean([entry[name] for entry in logged], axis=0).tolist() for name, theirs in names.items()},
        }
    return out


def start_jax(args: argparse.Namespace, agent: str, dataset_dir: Path) -> subprocess.Popen:
    """OGBench's JAX run of ``agent``, started (``bench/jax_fidelity.py`` under ``--jax-python``)."""
    script = str(Path(__file__).with_name("jax_fidelity.py"))
    command = [args.jax_python, script, "--impls", args.ogbench_impls, "--agent", agent, "--dataset", args.dataset,
               "--dataset-dir", str(dataset_dir), "--seeds", args.seeds, "--batch", str(args.batch),
               "--hidden", args.hidden, "--eval-steps", args.eval_steps, "--episodes", str(args.eval_episodes),
               "--loss-window", str(args.loss_window)]  # fmt: skip
    env = {"MUJOCO_GL": "egl", **_env()}
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def jax_result(process: subprocess.Popen) -> dict[int, dict[str, list[float]]]:
    """The JAX run's ``{step: {measure: [per seed]}}`` once it ends."""
    stdout, stderr = process.communicate()
    if process.returncode != 0:
        raise RuntimeError(f"the JAX run failed:\n{stderr[-3000:]}")
    return {int(k): v for k, v in json.loads(stdout.strip().splitlines()[-1]).items()}


def _env() -> dict[str, str]:
    import os

    return dict(os.environ)


def _parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jax-python", required=True)
    parser.add_argument("--ogbench-impls", required=True)
    parser.add_argument("--agents", default="hiql,gcbc")
    parser.add_argument("--dataset", default=DEFAULT_DATASET, help="an OGBench dataset name (navigate, generated)")
    parser.add_argument("--dataset-dir", default="/tmp/fidelity-data")
    parser.add_argument("--episodes", type=int, default=200, help="episodes of the generated dataset")
    parser.add_argument("--generation-seed", type=int, default=0, help="seed of the generated dataset")
    parser.add_argument("--seeds", default="0,1,2,3,4,5,6,7")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--eval-steps", default="2000,10000")
    parser.add_argument("--eval-episodes", type=int, default=5, help="evaluation episodes per task")
    parser.add_argument("--loss-window", type=int, default=200, help="steps each training loss is averaged over")
    parser.add_argument("--compile", action="store_true", help="torch.compile our step (float32 either way)")
    parser.add_argument(
        "--side-by-side",
        action="store_true",
        help="run JAX's and ours at the same time (faster on two cores; their times then say nothing)",
    )
    parser.add_argument("--json", help="write every per-seed number to this file")
    return parser.parse_args()


def _ensure_dataset(args: argparse.Namespace, dataset_dir: Path) -> None:
    """Generate ``--dataset`` into ``dataset_dir`` (``--episodes``, ``--generation-seed``) unless it is there."""
    name = args.dataset
    if not (dataset_dir / f"{name}.npz").exists():
        from gcrl_hpo.data.generation import generate_dataset

        start = time.perf_counter()
        generate_dataset(name, episodes=args.episodes, dataset_dir=dataset_dir, seed=args.generation_seed)
        seconds = time.perf_counter() - start
        print(f"generated {name} ({args.episodes} episodes, seed {args.generation_seed}) in {seconds:.0f} s")


def _run_agent(
    args: argparse.Namespace, agent: str, dataset_dir: Path, seeds: list[int], hidden: tuple[int, ...], steps: list[int]
) -> tuple[dict, dict, float, float]:
    """(JAX's results, ours, JAX's seconds, our seconds) of ``agent``: JAX's run first, or beside ours with
    ``--side-by-side`` (its seconds then counted from our start)."""
    start = time.perf_counter()
    process = start_jax(args, agent, dataset_dir)
    if not args.side_by_side:
        reference = jax_result(process)
    jax_seconds = time.perf_counter() - start
    start = time.perf_counter()
    mine = ours(agent, args.dataset, dataset_dir, seeds, args.batch, hidden, steps, args.eval_episodes,
                args.loss_window, args.compile)  # fmt: skip
    our_seconds = time.perf_counter() - start
    if args.side_by_side:
        reference = jax_result(process)
        jax_seconds = time.perf_counter() - start
    return reference, mine, jax_seconds, our_seconds


def main() -> None:
    args = _parse_args()
    dataset_dir = Path(args.dataset_dir)
    _ensure_dataset(args, dataset_dir)
    seeds = [int(s) for s in args.seeds.split(",")]
    hidden = tuple(int(h) for h in args.hidden.split(","))
    steps = [int(s) for s in args.eval_steps.split(",")]
    print(f"B {args.batch}, {args.hidden}, {len(seeds)} seeds, {args.eval_episodes} episodes per task; "
          "mean ± std over seeds", flush=True)  # fmt: skip
    print(f"{'agent':5} {'step':>6} {'measure':14} {'JAX':>13} {'ours':>13} {'|diff|':>7} {'ok':>3}  time JAX/ours")
    records = {}
    for agent in args.agents.split(","):
        reference, mine, jax_seconds, our_seconds = _run_agent(args, agent, dataset_dir, seeds, hidden, steps)
        records[agent] = {"jax": reference, "ours": mine}
        for step in steps:
            print_step(agent, step, reference[step], mine[step], f"{jax_seconds:.0f}/{our_seconds:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))


def print_step(agent: str, step: int, reference: dict, mine: dict, seconds: str) -> None:
    """One agent's rows at one step: the evaluations against the tolerances, then the training losses."""
    for measure, tolerance in TOLERANCE.items():
        a, b = np.asarray(reference[measure]), np.asarray(mine[measure])
        diff = abs(a.mean() - b.mean())
        print(f"{agent:5} {step:>6} {measure:14} {a.mean():6.3f} ± {a.std():4.2f} {b.mean():6.3f} ± "
              f"{b.std():4.2f} {diff:7.3f} {'yes' if diff <= tolerance else 'NO':>3}  {seconds}")  # fmt: skip
    for loss in LOSSES.get(agent, {}).values():
        a, b = np.asarray(reference[loss]), np.asarray(mine[loss])
        relative = abs(a.mean() - b.mean()) / max(abs(a.mean()), 1e-12)
        print(f"{agent:5} {step:>6} {loss:22} {a.mean():8.4f} ± {a.std():6.4f} {b.mean():8.4f} ± "
              f"{b.std():6.4f}  relative diff {relative:.3f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
