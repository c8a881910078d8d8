"""``gcrl-hpo plan SPEC``: what a landscape will cost on this machine, measured before it runs. Nothing is written."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, error_console, user_errors


def plan_command(
    spec_path: Path = typer.Argument(..., help="Landscape spec (TOML), e.g. studies/quickstart.toml."),
    device: str | None = typer.Option(None, "--device", help="Device to measure and project on (default: the spec's)."),
    workers: int = typer.Option(1, "--workers", min=1, help="Workers, each with a device like this one."),
    members_per_worker: int | None = typer.Option(
        None, "--members-per-worker", min=1, help="Members one worker trains at once (default: the spec's)."
    ),
    compile: bool | None = typer.Option(
        None, "--compile/--no-compile", help="Measure the torch.compile'd step (default: the spec's [worker] compile)."
    ),
    dataset_dir: str | None = typer.Option(None, "--dataset-dir", help="Dataset folder (default: the spec's)."),
    synthetic_data: bool | None = typer.Option(
        None,
        "--synthetic-data/--no-synthetic-data",
        help="Measure on random data of the env's sizes instead of the dataset. Default: only when the dataset "
        "files are missing (with a note); --no-synthetic-data requires them.",
        show_default=False,
    ),
    measure_steps: int = typer.Option(3, "--measure-steps", min=1, help="Timed update steps (at least)."),
    measure_members: int | None = typer.Option(
        None, "--measure-members", min=1, help="Members of the timed steps (default: min(batch, 8) on a CPU)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the plan as JSON."),
) -> None:
    """Measure what SPEC costs on this device (memory, member-steps/s, env steps/s) and project its wall time."""
    from gcrl_hpo.landscape.spec import load_spec
    from gcrl_hpo.orchestration.plan import dataset_files_missing, plan_landscape

    with user_errors():
        spec = load_spec(spec_path)
        if dataset_dir is not None:
            spec = dataclasses.replace(spec, dataset_dir=dataset_dir)
        synthetic = synthetic_data
        if synthetic is None:
            missing = dataset_files_missing(spec)
            synthetic = bool(missing)
            if missing:
                error_console.print(
                    f"[yellow]note[/]: {', '.join(str(p) for p in missing)} not found: measuring on synthetic data of "
                    f"the environment's sizes (pass --dataset-dir, or --no-synthetic-data to require the files)",
                    highlight=False,
                    soft_wrap=True,
                )

        def progress(line: str) -> None:
            error_console.print(f"[dim]measuring {line}[/]", highlight=False, soft_wrap=True)

        plan = plan_landscape(
            spec,
            device=device,
            workers=workers,
            members_per_worker=members_per_worker,
            compile=compile,
            synthetic_data=synthetic,
            measure_steps=measure_steps,
            measure_members=measure_members,
            on_progress=progress,
        )
        if as_json:
            typer.echo(json.dumps(plan.to_dict(), indent=2))
            return
        render_plan(plan)


def render_plan(plan: Any) -> None:
    """The plan as three rich tables (measured, layout, projection) and its notes."""
    from gcrl_hpo.orchestration.plan import format_seconds

    console.print(_measured_table(plan))
    console.print(_layout_table(plan))
    console.print(_projection_table(plan))
    summary = f"total: {format_seconds(plan.total_seconds)} wall with {plan.workers} worker(s) on {plan.device}"
    if plan.gpu_hours is not None:
        summary += f", {plan.gpu_hours:,.1f} GPU-hours"
    console.print(summary, highlight=False)
    for note in plan.notes:
        console.print(f"[dim]note: {note}[/]", highlight=False, soft_wrap=True)


def _measured_table(plan: Any) -> Table:
    """What was measured and how: the costliest structure, the step, evaluation, diagnostics, checkpoints, memory."""
    measured = Table(
        title=f"{plan.name}: {plan.agent} on {plan.dataset}, measured on {plan.device} ({plan.device_name}) "
        f"in {plan.measure_seconds:.0f} s"
    )
    for column in ("", "measured", "how"):
        measured.add_column(column, justify="left")
    if plan.structure:
        measured.add_row(
            "costliest structure",
            ", ".join(f"{name} = {value:,}" for name, value in plan.structure),
            "every measurement below is of this structure: an upper bound for the cheaper ones",
        )
    for row in _cost_rows(plan) + _memory_rows(plan):
        measured.add_row(*row)
    return measured


def _cost_rows(plan: Any) -> list[tuple[str, str, str]]:
    """The measured rows of training, evaluation, diagnostics and checkpoints: ``(what, measured, how)``."""
    from gcrl_hpo.orchestration.plan import format_bytes

    t, ev, diag, batch = plan.training, plan.evaluation, plan.diagnostics, plan.batch_members
    training = (
        "training",
        f"{t.member_steps_per_s:,.1f} member-steps/s",
        f"M = {t.members}: {t.steps} {'compiled' if t.compiled else 'eager'} steps in {t.seconds:.2f} s after a "
        f"{t.warmup_seconds:.1f} s warm-up step; scaled per member",
    )
    evaluation = (
        "evaluation",
        f"{ev.env_steps_per_s(batch):,.0f} env steps/s",
        f"batch of {batch}: {ev.lanes(batch)} lanes, episodes of {ev.episode_steps} steps; per lane step "
        f"{ev.env_seconds_per_step * 1e3:.3f} ms, reset {ev.env_seconds_per_episode * 1e3:.2f} ms, policy call "
        f"{ev.policy_seconds_fixed * 1e3:.2f} + {ev.policy_seconds_per_member * 1e3:.3f}·U ms"
        + (", overlapped" if ev.overlap else ""),
    )
    diagnostics = (
        "diagnostics",
        f"{diag.seconds_per_member:.3g} s per member",
        f"{diag.pairs:,} (anchor, goal) pairs; {diag.build_seconds:.2f} s to build the probe per job",
    )
    checkpoints = (
        "checkpoints",
        f"{format_bytes(plan.checkpoint.bytes_per_member)} per member",
        f"{plan.checkpoint.seconds_per_member * 1e3:.1f} ms to serialise; "
        f"{format_bytes(plan.checkpoint_bytes_per_phase)} per phase with keep = all",
    )
    return [training, evaluation, diagnostics, checkpoints]


def _memory_rows(plan: Any) -> list[tuple[str, str, str]]:
    """The measured memory of one member and of a worker's batch: ``(what, measured, how)``."""
    from gcrl_hpo.orchestration.plan import format_bytes

    mem = plan.memory
    one_member = ("memory: one member", format_bytes(mem.one_member_bytes), f"state + one step; {mem.method}")
    worker_batch = (
        "memory: worker batch",
        format_bytes(mem.worker_bytes),
        f"{mem.worker_members} members ({'measured' if mem.worker_measured else 'extrapolated'}): state "
        f"{format_bytes(mem.state_bytes_per_member)}/member (P = {mem.params_per_member:,}), dataset "
        f"{format_bytes(mem.dataset_device_bytes or mem.dataset_host_bytes)}, eval envs "
        f"{format_bytes(mem.eval_env_host_bytes)} (host)",
    )
    return [one_member, worker_batch]


def _layout_table(plan: Any) -> Table:
    from gcrl_hpo.orchestration.plan import format_bytes

    mem, batch = plan.memory, plan.batch_members
    layout = Table(title=f"layout with {plan.workers} worker(s)")
    layout.add_column("", justify="left")
    layout.add_column("", justify="right")
    layout.add_row("members per phase", f"{plan.members_per_phase:,} ({plan.design_size} configs × {plan.seeds} seeds)")
    layout.add_row("members per worker (batch)", f"{plan.members_per_worker:,} ({batch:,})")
    layout.add_row("worker batches per phase", str(plan.batches_per_phase))
    layout.add_row("rounds per phase", f"{plan.rounds_per_phase} (batches / {plan.workers} workers, rounded up)")
    layout.add_row("memory per worker", format_bytes(mem.worker_bytes))
    fits = "unknown"
    if mem.max_members_per_worker is not None:
        fits = (
            f"{mem.max_members_per_worker:,} (whole configs: {mem.max_members_per_worker_whole:,}) in "
            f"{format_bytes(mem.device_memory_bytes)} {mem.device_memory_source}"
        )
    layout.add_row("largest members_per_worker that fits", fits)
    return layout


def _projection_table(plan: Any) -> Table:
    from gcrl_hpo.orchestration.plan import format_seconds

    projection = Table(title="projected wall time")
    for column in ("phase", "steps", "members", "batches", "rounds", "member-steps", "training", "evaluation",
                   "diagnostics", "checkpoints", "wall"):  # fmt: skip
        projection.add_column(column, justify="right")
    rows = ([plan.calibration] if plan.calibration is not None else []) + list(plan.phases)
    for p in rows:
        projection.add_row(
            "calibration" if p.phase == 0 else str(p.phase),
            f"{p.start_step:,} → {p.end_step:,}",
            f"{p.members:,}",
            str(len(p.batches)),
            str(p.rounds),
            f"{p.member_steps:,}",
            format_seconds(p.train_seconds),
            format_seconds(p.eval_seconds),
            format_seconds(p.diagnostics_seconds),
            format_seconds(p.checkpoint_seconds),
            format_seconds(p.seconds),
        )
    if plan.eval_setup_seconds or plan.compile_seconds:
        compiling = format_seconds(plan.compile_seconds) if plan.compile_seconds else ""
        one_off = format_seconds(plan.eval_setup_seconds + plan.compile_seconds)
        projection.add_row(
            "one-off", "", "", "", "", "", compiling, format_seconds(plan.eval_setup_seconds), "", "", one_off
        )
    projection.add_row(
        "[bold]total[/]", "", "", "", "", f"{plan.member_steps:,}", format_seconds(plan.train_seconds),
        format_seconds(plan.eval_seconds), format_seconds(plan.diagnostics_seconds),
        format_seconds(plan.checkpoint_seconds), f"[bold]{format_seconds(plan.total_seconds)}[/]",
    )  # fmt: skip
    return projection
