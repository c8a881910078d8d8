"""``gcrl-hpo data …``: list, generate and inspect OGBench datasets; train the expert that antmaze data needs."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.progress import rate_progress
from gcrl_hpo.data.folder import DATASET_DIR_ENV, resolve_dataset_dir
from gcrl_hpo.data.names import KNOWN_DATASETS, parse_dataset_name

if TYPE_CHECKING:
    import numpy as np

    from gcrl_hpo.agents.sac import SACConfig
    from gcrl_hpo.data.summary import DatasetSummary
    from gcrl_hpo.expert_training.train_online import OnlineConfig, OnlineProgress, OnlineResult

# The commands import numpy, the loader and the expert's module when they run: `gcrl-hpo status` loads this module too.

data_app = typer.Typer(rich_markup_mode=None, help="List, generate and inspect OGBench datasets.", no_args_is_help=True)
expert_app = typer.Typer(
    rich_markup_mode=None,
    help="Train the expert locomotion policies that collect OGBench's antmaze datasets.",
    no_args_is_help=True,
)
data_app.add_typer(expert_app, name="expert")

DatasetDirOption = typer.Option(
    None,
    "--dataset-dir",
    envvar=DATASET_DIR_ENV,
    help="Folder of the .npz files (default: OGBench's ~/.ogbench/data).",
    show_default=False,
)


@data_app.command("list")
def list_datasets(dataset_dir: Path | None = DatasetDirOption) -> None:
    """List OGBench's state-based datasets: which can be generated offline and which are in the dataset folder."""
    from gcrl_hpo.data.writer import dataset_paths
    from gcrl_hpo.expert.policy import default_expert_path

    directory = resolve_dataset_dir(dataset_dir)
    table = Table(title=f"OGBench datasets (folder: {directory})")
    # The names are what a user types: whole, on one line, at any width (the other columns fold).
    longest = max(len(name.name) for name in KNOWN_DATASETS.values() if not name.visual)
    table.add_column("dataset", no_wrap=True, min_width=longest)
    table.add_column("environment")
    table.add_column("generate offline")
    table.add_column("present", justify="center")
    ant_expert = default_expert_path("ant").is_file()
    for name in KNOWN_DATASETS.values():
        if name.visual:
            continue
        present = all(p.exists() for p in dataset_paths(directory, name.name))
        if name.family == "antmaze":
            how = "yes (ant expert)" if ant_expert else "after `data expert train ant` (or --expert)"
        else:
            how = "yes (OGBench oracle)" if name.generatable else "no (needs OGBench's expert policy)"
        table.add_row(name.name, name.env_name, how, "✓" if present else "")
    console.print(table)


@data_app.command("generate")
def generate(
    name: str = typer.Argument(..., help="OGBench dataset name, e.g. pointmaze-medium-navigate-v0."),
    episodes: int = typer.Option(..., "--episodes", min=1, help="Training episodes; 10 % more go to the -val file."),
    seed: int = typer.Option(0, "--seed", help="Random seed; the same seed writes the same file."),
    dataset_dir: Path | None = DatasetDirOption,
    max_episode_steps: int | None = typer.Option(
        None, "--max-episode-steps", min=2, help="States per episode (default OGBench's: 1001, stitch 201)."
    ),
    force: bool = typer.Option(False, "--force", help="Replace existing files."),
    expert: Path | None = typer.Option(
        None,
        "--expert",
        help="antmaze: the ant expert (.safetensors) to collect with (default: the shipped one, written by "
        "`gcrl-hpo data expert train ant`).",
        show_default=False,
    ),
    processes: int = typer.Option(
        1, "--processes", min=1, help="antmaze: collect in this many processes (the same seed writes the same file)."
    ),
) -> None:
    """Write NAME.npz and NAME-val.npz with OGBench's environments and scripted oracles (antmaze: the ant expert)."""
    from gcrl_hpo.data.generation import check_generatable, generate_dataset
    from gcrl_hpo.data.writer import dataset_paths, refuse_overwrite

    with user_errors():
        check_generatable(name, expert)
        directory = resolve_dataset_dir(dataset_dir)
        refuse_overwrite(dataset_paths(directory, name), force)
        with rate_progress("episodes") as progress:
            task = progress.add_task(f"generate {name}", total=None, rate=0.0, extra="")
            start = time.perf_counter()

            def report(done: int, total: int, steps: int) -> None:
                elapsed = max(time.perf_counter() - start, 1e-9)
                progress.update(
                    task,
                    completed=done,
                    total=total,
                    rate=done / elapsed,
                    extra=f"{steps / elapsed:,.0f} steps/s",
                )

            result = generate_dataset(
                name,
                episodes=episodes,
                dataset_dir=directory,
                seed=seed,
                force=force,
                max_episode_steps=max_episode_steps,
                progress=report,
                expert=expert,
                processes=processes,
            )
        console.print(
            f"wrote [bold]{result.train_path}[/] ({result.train_episodes} episodes, {result.train_states:,} states) "
            f"and [bold]{result.val_path}[/] ({result.val_episodes} episodes, {result.val_states:,} states) "
            f"in {result.seconds:.1f} s"
        )


def _range(low: np.ndarray, high: np.ndarray) -> str:
    return f"[{float(low.min()):.3g}, {float(high.max()):.3g}]"


def _summary_table(title: str, summaries: list[tuple[str, DatasetSummary]]) -> Table:
    files = "\n".join(f"{split}: {summary.source}" for split, summary in summaries)
    table = Table(title=title, caption=files)
    table.add_column("")
    for split, _ in summaries:
        table.add_column(split, justify="right")
    rows = [
        ("transitions", lambda s: f"{s.transitions:,}"),
        ("states", lambda s: f"{s.states:,}"),
        ("episodes", lambda s: f"{s.episodes:,}"),
        (
            "episode length min/mean/max",
            lambda s: f"{s.episode_length_min}/{s.episode_length_mean:.1f}/{s.episode_length_max}",
        ),
        ("observation dim", lambda s: str(s.obs_dim)),
        ("observation range", lambda s: _range(s.obs_min, s.obs_max)),
        ("action dim", lambda s: str(s.action_dim)),
        ("action range", lambda s: _range(s.action_min, s.action_max)),
        ("validation", lambda s: "[green]passed[/]"),
    ]
    for label, value in rows:
        table.add_row(label, *(value(s) for _, s in summaries))
    return table


def _dims_table(summary: DatasetSummary) -> Table:
    table = Table(title="observation ranges per dimension")
    table.add_column("dim", justify="right")
    table.add_column("min", justify="right")
    table.add_column("max", justify="right")
    for dim, (low, high) in enumerate(zip(summary.obs_min, summary.obs_max, strict=True)):
        table.add_row(str(dim), f"{low:.4g}", f"{high:.4g}")
    return table


@data_app.command("inspect")
def inspect(
    name_or_path: str = typer.Argument(..., help="A dataset name (looked up in the dataset folder) or a .npz path."),
    dataset_dir: Path | None = DatasetDirOption,
    dims: bool = typer.Option(False, "--dims", help="Also print each observation dimension's range."),
) -> None:
    """Validate a dataset and print its sizes and ranges (both splits for a name; the one file for a path)."""
    from gcrl_hpo.data.loading import ensure_dataset_files, env_observation_dim, load_dataset_file
    from gcrl_hpo.data.summary import summarize

    with user_errors():
        path = Path(name_or_path).expanduser()
        if path.suffix == ".npz" or path.exists():
            stem = path.name.removesuffix(".npz").removesuffix("-val")
            expected = env_observation_dim(stem) if stem in KNOWN_DATASETS else None
            files = [("file", path)]
            title = str(path)
        else:
            parsed = parse_dataset_name(name_or_path)
            train_path, val_path = ensure_dataset_files(parsed, resolve_dataset_dir(dataset_dir))
            expected = env_observation_dim(parsed)
            files = [("train", train_path), ("val", val_path)]
            title = f"{parsed.name} (environment {parsed.env_name})"
        summaries = [(split, summarize(load_dataset_file(p, expected))) for split, p in files]
        console.print(_summary_table(title, summaries))
        if dims:
            console.print(_dims_table(summaries[0][1]))


def _widths(text: str) -> tuple[int, ...]:
    try:
        widths = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not a comma-separated list of widths, e.g. 256,256") from None
    if not widths or min(widths) < 1:
        raise typer.BadParameter(f"{text!r}: widths must be positive")
    return widths


@expert_app.command("train")
def train_expert(
    robot: str = typer.Argument("ant", help="The robot: ant (humanoid and antball are not supported yet)."),
    steps: int = typer.Option(400_000, "--steps", min=1, help="Env steps per seed (OGBench: 400,000)."),
    seeds: int = typer.Option(1, "--seeds", min=1, help="Experts trained at once (batched members); the best is kept."),
    seed: int = typer.Option(0, "--seed", min=0, help="First seed; member k uses seed + k."),
    out: Path | None = typer.Option(
        None,
        "--out",
        help="Folder for ant.safetensors and ant.json (default: the shipped gcrl_hpo/expert/assets, which "
        "`data generate antmaze-…` uses).",
        show_default=False,
    ),
    device: str = typer.Option("cpu", "--device", help="Torch device of the networks and replay (cpu, cuda, cuda:1)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing expert."),
    seed_steps: int = typer.Option(10_000, "--seed-steps", min=1, help="Random-action steps before the first update."),
    eval_every: int = typer.Option(100_000, "--eval-every", min=1, help="Env steps between evaluations."),
    eval_episodes: int = typer.Option(50, "--eval-episodes", min=1, help="Evaluation episodes per seed."),
    hidden: str = typer.Option("256,256", "--hidden", help="Actor and critic hidden widths."),
    threads: int | None = typer.Option(
        None, "--threads", min=1, help="Torch CPU threads (default torch's; on a busy machine 1 can be faster)."
    ),
) -> None:
    """Train the SAC ant expert on OGBench's directional ant task and write it (safetensors + JSON + sha256).

    The seeds train together (own env, replay slice, random streams); the best final evaluation return is written.
    """
    import torch

    from gcrl_hpo.agents.sac import SACConfig
    from gcrl_hpo.expert_training.train_online import OnlineConfig
    from gcrl_hpo.landscape.execution import check_device_available

    with user_errors():
        _check_robot(robot)
        check_device_available(device)
        widths = _widths(hidden)
        config = OnlineConfig(
            total_steps=steps,
            seed_steps=min(seed_steps, steps),
            eval_every=eval_every,
            eval_episodes=eval_episodes,
        )
        sac_config = SACConfig(actor_hidden=widths, critic_hidden=widths)
        if threads is not None:
            torch.set_num_threads(threads)
        member_seeds = list(range(seed, seed + seeds))
        console.print(
            f"training {seeds} ant expert(s) (seeds {member_seeds[0]}–{member_seeds[-1]}) for {steps:,} env steps "
            f"on {device}"
        )
        result, written = _train_experts_with_progress(member_seeds, config, sac_config, out, device, force)
        _print_experts(result, written)


def _train_experts_with_progress(
    member_seeds: list[int], config: OnlineConfig, sac_config: SACConfig, out: Path | None, device: str, force: bool
) -> tuple[OnlineResult, Path]:
    """:func:`~gcrl_hpo.expert_training.ant_expert.train_ant_experts` under a progress bar of the env steps, with
    the updates per second, the recent return and the best evaluation return."""
    from gcrl_hpo.expert_training.ant_expert import train_ant_experts

    with rate_progress("env steps") as progress:
        task = progress.add_task("SAC ant", total=config.total_steps, rate=0.0, extra="")

        def report(status: OnlineProgress) -> None:
            recent = "–" if status.recent_return is None else f"{status.recent_return:+.2f}"
            extra = f"{status.updates_per_second:,.0f} updates/s  return {recent}"
            if status.eval_returns is not None:
                extra += f"  eval best {max(status.eval_returns):+.2f}"
            progress.update(task, completed=status.env_steps, rate=status.env_steps_per_second, extra=extra)

        return train_ant_experts(
            member_seeds,
            config,
            sac_config,
            out_dir=out,
            device=device,
            force=force,
            command=shlex.join(["gcrl-hpo", *sys.argv[1:]]),
            progress=report,
        )


def _check_robot(robot: str) -> None:
    """Refuse a robot whose expert cannot be trained here, saying why."""
    from gcrl_hpo.expert.policy import ExpertError

    if robot != "ant":
        reasons = {
            "humanoid": "OGBench's humanoid expert takes 40M env steps with another reward and critic",
            "antball": "OGBench's ant-ball expert (antsoccer) takes 12M env steps on online-antball-v0",
        }
        raise ExpertError(
            f"robot {robot!r} is not supported: only ant can be trained here"
            + (f" ({reasons[robot]})" if robot in reasons else "")
        )


def _print_experts(result: OnlineResult, written: Path) -> None:
    """The seeds' final evaluation (the kept one starred) and where the expert was written."""
    table = Table(title="final evaluation (temperature 0)")
    table.add_column("seed", justify="right")
    table.add_column("return mean", justify="right")
    table.add_column("return std", justify="right")
    table.add_column("diverged", justify="center")
    best = result.best_index
    for m, member_seed in enumerate(result.seeds):
        returns = result.final_eval_returns[m]
        mark = " ★" if m == best else ""
        diverged = "✗" if result.diverged[m] else ""
        table.add_row(f"{member_seed}{mark}", f"{returns.mean():.2f}", f"{returns.std():.2f}", diverged)
    console.print(table)
    console.print(
        f"wrote [bold]{written}[/] and [bold]{written.with_suffix('.json')}[/] (seed {result.seeds[best]}, "
        f"{result.updates:,} updates, {result.seconds / 60:.1f} min)"
    )


@expert_app.command("evaluate")
def evaluate_expert(
    mazes: list[str] = typer.Argument(
        None, help="antmaze environments (default: antmaze-medium-v0 antmaze-large-v0).", show_default=False
    ),
    expert: Path | None = typer.Option(
        None, "--expert", help="The expert (.safetensors; default: the shipped one).", show_default=False
    ),
    episodes: int = typer.Option(10, "--episodes", min=1, help="Episodes per evaluation task (5 tasks)."),
    seed: int = typer.Option(
        0, "--seed", min=0, help="Seeds every episode: its reset and the maze's start and goal jitter (reproducible)."
    ),
    max_episode_steps: int | None = typer.Option(
        None, "--max-episode-steps", min=1, help="Shorter episodes than the env's 1000 (for quick checks)."
    ),
) -> None:
    """Success of the navigate controller (the expert steered by the maze's oracle subgoal direction, no noise) in
    each maze's 5 evaluation tasks: the real test of an ant expert before it collects antmaze data."""
    from gcrl_hpo.data.generation.antmaze import evaluate_navigate_controller, load_ant_expert
    from gcrl_hpo.expert.policy import default_expert_path

    with user_errors():
        policy = load_ant_expert(expert or default_expert_path("ant"))
        table = Table(title=f"navigate controller, {episodes} episodes per task")
        table.add_column("maze")
        for task in range(1, 6):
            table.add_column(f"task {task}", justify="right")
        table.add_column("mean", justify="right")
        for maze in mazes or ["antmaze-medium-v0", "antmaze-large-v0"]:
            with rate_progress("episodes") as progress:
                bar = progress.add_task(maze, total=5 * episodes, rate=0.0, extra="")
                rates = evaluate_navigate_controller(
                    maze,
                    policy,
                    episodes_per_task=episodes,
                    seed=seed,
                    max_episode_steps=max_episode_steps,
                    on_episode=lambda *_, bar=bar: progress.advance(bar),
                )
            mean = sum(rates.values()) / len(rates)
            table.add_row(maze, *(f"{rates[k]:.2f}" for k in range(1, 6)), f"{mean:.2f}")
        console.print(table)
