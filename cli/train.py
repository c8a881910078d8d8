"""``gcrl-hpo train``: K seeds of one (η, α) point trained as batched members, evaluated, checkpointed."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.progress import rate_progress
from gcrl_hpo.data.folder import DATASET_DIR_ENV
from gcrl_hpo.errors import GcrlHpoError

if TYPE_CHECKING:
    from gcrl_hpo.training.single_run import TrainingRequest, TrainingResult


def _dims(text: str | None, option: str) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        dims = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        dims = ()
    if not dims or min(dims) < 1:
        raise GcrlHpoError(f"{option} takes comma-separated positive widths such as 64,64; got {text!r}")
    return dims


def train(
    agent: str = typer.Option(..., "--agent", help="gciql, gcivl, qrl, crl, gcbc or hiql."),
    dataset: str = typer.Option(..., "--dataset", help="OGBench dataset name, e.g. pointmaze-medium-navigate-v0."),
    steps: int = typer.Option(..., "--steps", min=1, help="Gradient steps per member."),
    learning_rate: float = typer.Option(3e-4, "--learning-rate", min=0.0, help="η, one for every optimiser."),
    awr_temperature: float = typer.Option(None, "--awr-temperature", min=0.0, help="α (default: the agent's)."),
    seeds: int = typer.Option(1, "--seeds", min=1, help="Seeds, trained together as members."),
    first_seed: int = typer.Option(0, "--first-seed", min=0, help="Seeds are first_seed … first_seed+K−1."),
    hidden: str | None = typer.Option(None, "--hidden", help="Hidden widths of actor and value nets, e.g. 64,64."),
    latent: int | None = typer.Option(None, "--latent", min=1, help="Latent size (QRL, CRL)."),
    batch_size: int | None = typer.Option(None, "--batch-size", min=2, help="Minibatch size (default 1024)."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, cuda:1, …"),
    episodes: int = typer.Option(2, "--episodes", min=1, help="Evaluation episodes per task (5 tasks)."),
    eval_workers: int = typer.Option(0, "--eval-workers", min=0, help="Processes that step the environments."),
    dataset_dir: Path | None = typer.Option(None, "--dataset-dir", envvar=DATASET_DIR_ENV, show_default=False),
    out: Path = typer.Option(Path("runs"), "--out", help="Folder for the member checkpoints."),
    compile: bool = typer.Option(False, "--compile/--no-compile", help="torch.compile the step (for long runs)."),
    precision: str = typer.Option(
        "float32",
        "--precision",
        help="float32, bfloat16 (bf16 hidden layers, float32 heads, losses and optimiser) or tf32 (CUDA matmuls).",
    ),
) -> None:
    """Train K seeds of one configuration as batched members, evaluate them and write checkpoints."""
    from gcrl_hpo.agents.config import check_precision
    from gcrl_hpo.agents.registry import agent_class
    from gcrl_hpo.training.single_run import TrainingRequest

    with user_errors():
        overrides: dict = {}
        dims = _dims(hidden, "--hidden")
        if dims is not None:
            overrides.update(actor_hidden=dims, value_hidden=dims)
        if latent is not None:
            overrides["latent_dim"] = latent
        if batch_size is not None:
            overrides["batch_size"] = batch_size
        if awr_temperature is not None and not agent_class(agent).uses_temperature:
            raise GcrlHpoError(f"{agent} has no α (AWR temperature): leave out --awr-temperature")
        alpha = awr_temperature if awr_temperature is not None else agent_class(agent).default_config().awr_temperature
        request = TrainingRequest(
            agent=agent,
            dataset=dataset,
            steps=steps,
            learning_rate=learning_rate,
            awr_temperature=alpha,
            seeds=seeds,
            first_seed=first_seed,
            config_overrides=overrides,
            dataset_dir=str(dataset_dir) if dataset_dir is not None else None,
            device=device,
            episodes_per_task=episodes,
            eval_workers=eval_workers,
            out_dir=str(out),
            compile=compile,
            precision=check_precision(precision),
            log_every=max(1, min(50, steps // 20)),
        )
        result = _train_with_progress(request, f"train {agent} × {seeds} seeds")
        point = f"η={learning_rate:g}" + (f", α={alpha:g}" if agent_class(agent).uses_temperature else "")
        _print_result(result, f"{agent} on {dataset}: {point}, {steps} steps", steps * seeds)


def _train_with_progress(request: TrainingRequest, label: str) -> TrainingResult:
    """:func:`~gcrl_hpo.training.single_run.run_training` under a progress bar: the steps (rate, losses), then the
    evaluation's episodes."""
    from gcrl_hpo.training.single_run import run_training

    with rate_progress("steps") as progress:
        task = progress.add_task(label, total=request.steps, rate=0.0, extra="")
        eval_task = None
        start = time.perf_counter()

        def on_train(step: int, total: int, info: dict[str, float]) -> None:
            losses = "  ".join(f"{k} {v:.3g}" for k, v in info.items() if k.endswith("loss"))
            rate = step / max(time.perf_counter() - start, 1e-9)
            progress.update(task, completed=step, rate=rate, extra=losses)

        def on_eval(done: int, total: int) -> None:
            nonlocal eval_task
            if eval_task is None:
                eval_task = progress.add_task("evaluate", total=total, rate=0.0, extra="episodes")
            progress.update(eval_task, completed=done)

        return run_training(request, on_train, on_eval)


def _print_result(result: TrainingResult, title: str, member_steps: int) -> None:
    """The members' table (seed, success, R_dist, divergence, steps, checkpoint) and the means."""
    table = Table(title=title)
    for column in ("seed", "success", "R_dist", "diverged", "steps", "checkpoint"):
        table.add_column(column, justify="right" if column != "checkpoint" else "left")
    evaluation = result.evaluation
    for index, member in enumerate(result.members):
        diverged = result.diverged_at[index]
        table.add_row(
            str(member.init_seed),
            f"{evaluation.success[index]:.3f}",
            f"{evaluation.r_dist[index]:.3f}",
            f"at step {diverged}" if diverged >= 0 else "no",
            str(result.steps[index]),
            str(result.checkpoints[index]) if result.checkpoints else "",
        )
    console.print(table)
    console.print(
        f"mean success {float(evaluation.success.mean()):.3f}, mean R_dist {float(evaluation.r_dist.mean()):.3f}; "
        f"training {result.train_seconds:.1f} s ({member_steps / max(result.train_seconds, 1e-9):.1f} "
        "member-steps/s)"
    )
