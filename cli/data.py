"""``gcrl-hpo data …``: list, generate and inspect OGBench datasets."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, rate_progress, user_errors
from gcrl_hpo.data.loading import (
    DATASET_DIR_ENV,
    ensure_dataset_files,
    env_observation_dim,
    load_dataset_file,
    resolve_dataset_dir,
)
from gcrl_hpo.data.names import KNOWN_DATASETS, parse_dataset_name
from gcrl_hpo.data.summary import DatasetSummary, summarize
from gcrl_hpo.data.writer import dataset_paths, refuse_overwrite

data_app = typer.Typer(help="List, generate and inspect OGBench datasets.", no_args_is_help=True)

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
    directory = resolve_dataset_dir(dataset_dir)
    table = Table(title=f"OGBench datasets (folder: {directory})")
    table.add_column("dataset")
    table.add_column("environment")
    table.add_column("generate offline")
    table.add_column("present", justify="center")
    for name in KNOWN_DATASETS.values():
        if name.visual:
            continue
        present = all(p.exists() for p in dataset_paths(directory, name.name))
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
) -> None:
    """Write NAME.npz and NAME-val.npz with OGBench's environments and scripted oracles."""
    from gcrl_hpo.data.generation import check_generatable, generate_dataset

    with user_errors():
        check_generatable(name)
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
