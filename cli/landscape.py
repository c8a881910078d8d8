"""``gcrl-hpo run / worker / status / list / dashboard``: landscapes in the storage."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from gcrl_hpo.cli.console import console, error_console, user_errors
from gcrl_hpo.cli.progress import LandscapeProgress
from gcrl_hpo.orchestration.events import (
    Event,
    SnapshotRefused,
    TrialResumed,
    TrialsClaimed,
    TrialsCompleted,
    TrialsReleased,
)

StorageOption = typer.Option(
    None,
    "--storage",
    envvar="GCRL_HPO_STORAGE",
    help="Optuna storage URL (default sqlite:///gcrl-hpo-data/gcrl_hpo.db); postgresql://… for many workers.",
    show_default=False,
)
ArtifactsOption = typer.Option(
    None,
    "--artifacts",
    envvar="GCRL_HPO_ARTIFACTS",
    help="Artifact store: a folder (default gcrl-hpo-data/artifacts) or s3://bucket/prefix.",
    show_default=False,
)


DatasetDirOption = typer.Option(
    None,
    "--dataset-dir",
    envvar="GCRL_HPO_DATASET_DIR",
    help="This machine's dataset folder (default: the spec's dataset_dir). Execution only: never part of the identity.",
    show_default=False,
)
DeviceOption = typer.Option(
    None,
    "--device",
    envvar="GCRL_HPO_DEVICE",
    help="Torch device here: cpu, cuda, cuda:<i>, mps, xpu (default: the spec's device).",
    show_default=False,
)
MembersOption = typer.Option(
    None,
    "--members-per-worker",
    envvar="GCRL_HPO_MEMBERS_PER_WORKER",
    min=1,
    help="Members one worker trains as one batch here (default: the spec's [worker] members_per_worker).",
    show_default=False,
)


def execution_from_options(dataset_dir: str | None, device: str | None, members: int | None, compile: bool | None):
    from gcrl_hpo.landscape.execution import Execution

    return Execution(dataset_dir=dataset_dir, device=device, members_per_worker=members, compile=compile or None)


def time_split_text(overview: Any) -> str:
    """Where the landscape's batch time went, per part and per phase (from the trials' records)."""
    totals: dict[str, float] = {}
    per_phase = []
    for phase in overview.phases:
        seconds = phase.seconds or {}
        for part, value in seconds.items():
            totals[part] = totals.get(part, 0.0) + value
        if seconds:
            per_phase.append(f"phase {phase.phase} " + " + ".join(f"{v:.0f}" for v in seconds.values()) + " s")
    parts = ", ".join(f"{part} {value:.0f} s" for part, value in totals.items())
    return f"batch time, summed over its phases: {parts} ({'; '.join(per_phase)})"


def landscape_table(storage: Any, landscape: str, top: int | None = None) -> Table:
    """Every configuration's seed-mean success (and R_dist) per phase; the best of each phase marked."""
    from gcrl_hpo.analysis.overview import landscape_overview

    return _config_table(landscape_overview(storage, landscape), top)


def _config_table(overview: Any, top: int | None = None) -> Table:
    landscape = overview.name
    phases = [p.phase for p in overview.phases if p.started]
    table = Table(title=f"{landscape}: {overview.agent} on {overview.dataset}, seed-mean success (R_dist)")
    table.add_column("config", justify="right")
    table.add_column("η", justify="right")
    table.add_column("α", justify="right")
    extra = list(overview.axes[2:])
    for name in extra:
        table.add_column(name.removeprefix("sampling."), justify="right")
    for phase in phases:
        table.add_column(f"phase {phase}", justify="right")
    ranked = overview.ranked()
    for row in ranked[:top] if top else ranked:
        cells = []
        for phase in phases:
            if phase not in row.results:
                cells.append("")
                continue
            success, r_dist = row.results[phase]
            mark = " ★" if overview.best_index(phase) == row.index else ""
            cells.append(f"{success:.2f} ({r_dist:.2f}){mark}")
        params = row.params
        axes = [f"{params[name]:.4g}" if name in params else "" for name in extra]
        table.add_row(
            str(row.index), f"{params['learning_rate']:.2e}", f"{params['awr_temperature']:.1f}", *axes, *cells
        )
    return table


def run(
    spec_path: Path = typer.Argument(..., exists=False, help="Landscape spec (TOML), e.g. studies/quickstart.toml."),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    workers: int = typer.Option(1, "--workers", min=1, help="Local worker processes."),
    compile: bool = typer.Option(False, "--compile/--no-compile", help="torch.compile each worker's step."),
    dataset_dir: str | None = DatasetDirOption,
    device: str | None = DeviceOption,
    members_per_worker: int | None = MembersOption,
) -> None:
    """Create or resume the landscape of SPEC and drive it to the end; print the landscape table.

    Everything is checked before the storage is touched: the spec, the device, the dataset files (present, valid,
    and the same data as the stored landscape's), and, when the landscape exists, that SPEC has its identity
    (dataset_dir, device and [worker] settings may differ per machine; the refusal names every other field).

    Example: gcrl-hpo run studies/quickstart.toml --workers 2"""
    from gcrl_hpo.analysis.overview import landscape_overview
    from gcrl_hpo.analysis.publish import PhasePublisher
    from gcrl_hpo.landscape.spec import load_spec
    from gcrl_hpo.orchestration.runner import run_landscape
    from gcrl_hpo.orchestration.stopping import WorkerStopped, exit_at_once, stop_on_signals
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        spec = load_spec(spec_path)
        start = time.perf_counter()
        try:
            # SIGTERM / SIGHUP (a scheduler's stop): the claimed trials are snapshotted and released, then exit 143/129.
            with stop_on_signals(), LandscapeProgress(spec.name) as progress:
                execution = execution_from_options(dataset_dir, device, members_per_worker, compile)
                run_landscape(
                    spec,
                    storage,
                    artifacts,
                    workers=workers,
                    on_event=progress.on_event,
                    execution=execution,
                    on_phase_complete=PhasePublisher(artifacts),
                )
        except WorkerStopped as stopped:
            _report_stopped(stopped)
            exit_at_once(stopped.exit_code)
        console.print()
        overview = landscape_overview(open_storage(storage, create=False), spec.name)
        console.print(_config_table(overview))
        console.print(f"landscape {spec.name} complete in {time.perf_counter() - start:.0f} s", highlight=False)
        console.print(time_split_text(overview), highlight=False, soft_wrap=True)


def _report_stopped(stopped: Any) -> None:
    released = ", ".join(str(n) for n in stopped.released) or "none held"
    error_console.print(
        f"[yellow]stopped[/] by {stopped.reason}: released trials {released}; {stopped.completed} completed before "
        "(a released trial resumes from its latest snapshot)",
        highlight=False,
        soft_wrap=True,
    )


def worker(
    landscape: str = typer.Argument(..., help="The landscape's name (as in its spec)."),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    compile: bool = typer.Option(False, "--compile/--no-compile", help="torch.compile the step."),
    dataset_dir: str | None = DatasetDirOption,
    device: str | None = DeviceOption,
    members_per_worker: int | None = MembersOption,
) -> None:
    """Join a landscape from any machine: claim waiting trials, train them, until the landscape is complete.

    The stored spec says what to train; --dataset-dir, --device and --members-per-worker say how on this machine.
    The dataset files are checked against the landscape's fingerprint before anything is claimed.

    Example: gcrl-hpo worker quickstart --storage postgresql://user@db/gcrl --artifacts s3://bucket/gcrl"""
    from gcrl_hpo.orchestration.stopping import WorkerStopped, exit_at_once, stop_on_signals
    from gcrl_hpo.orchestration.worker import run_worker

    with user_errors():
        execution = execution_from_options(dataset_dir, device, members_per_worker, compile)
        ctx = _worker_context(landscape, storage, artifacts, execution)
        # SIGTERM / SIGHUP (SLURM's preemption or time limit, a closed terminal): the claimed trials are snapshotted
        # and released, and the worker exits with 128 + the signal (143 / 129), so a scheduler sees it was stopped.
        try:
            with stop_on_signals():
                try:
                    done = run_worker(ctx, landscape, on_event=_print_worker_event)
                finally:
                    ctx.close()
        except WorkerStopped as stopped:
            _report_stopped(stopped)
            exit_at_once(stopped.exit_code)
        console.print(f"worker done: {done} trials completed")


def _worker_context(landscape: str, storage: str | None, artifacts: str | None, execution: Any) -> Any:
    """The worker's context on this machine, after the checks: the device (first: also on a landscape with nothing
    left to train), then the storage and the landscape's name (a clear error for an unknown one)."""
    from gcrl_hpo.landscape.execution import check_device_available
    from gcrl_hpo.orchestration.manager import load_landscape_spec
    from gcrl_hpo.orchestration.worker import WorkerContext
    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage

    if execution.device is not None:
        check_device_available(execution.device)
    rdb = open_storage(storage, create=False)
    load_landscape_spec(rdb, landscape)
    return WorkerContext(rdb, open_artifact_store(artifacts), execution=execution)


def _print_worker_event(event: Event) -> None:
    """One line for the worker's claims, completions, resumptions, refused snapshots and releases."""
    match event:
        case TrialsClaimed(phase=phase, trials=trials):
            console.print(f"phase {phase}: claimed trials {trials}")
        case TrialsCompleted(phase=phase, trials=trials):
            console.print(f"phase {phase}: completed trials {trials}")
        case TrialResumed():
            console.print(
                f"phase {event.phase}: trial {event.trial} resumes from step {event.step} "
                f"(snapshot of trial {event.trial_number})",
                soft_wrap=True,
            )
        case SnapshotRefused():
            error_console.print(
                f"[yellow]snapshot refused[/] (trial {event.trial} trains from the phase start): {event.reason}",
                highlight=False,
                soft_wrap=True,
            )
        case TrialsReleased():
            console.print(f"phase {event.phase}: released trials {event.trials} ({event.reason})", soft_wrap=True)


JsonOption = typer.Option(False, "--json", help="Print JSON (one object per landscape) instead of tables.")
StoredOnlyArtifactsOption = typer.Option(
    None,
    "--artifacts",
    envvar="GCRL_HPO_ARTIFACTS",
    help="Accepted as by every command; this one reads the storage only.",
    show_default=False,
)


def status(
    landscape: str | None = typer.Argument(None, help="A landscape name; all landscapes when left out."),
    storage: str | None = StorageOption,
    artifacts: str | None = StoredOnlyArtifactsOption,
    as_json: bool = JsonOption,
) -> None:
    """Show where landscapes stand: per phase configurations done / running / waiting / failed, and the table.

    Example: gcrl-hpo status quickstart --json"""

    from gcrl_hpo.analysis.overview import landscape_overview
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import list_landscapes

    with user_errors():
        rdb = open_storage(storage, create=False)
        names = [landscape] if landscape else list_landscapes(rdb)
        overviews = [landscape_overview(rdb, name) for name in names]
        if as_json:
            views = [o.to_dict() for o in overviews]
            _print_json(views[0] if landscape else views)
            return
        if not names:
            console.print("no landscapes in this storage yet (`gcrl-hpo run SPEC` creates one)")
        for overview in overviews:
            console.print(_phase_table(overview))
            if landscape:
                console.print(_config_table(overview, top=10))


def _print_json(data: Any) -> None:
    import json

    print(json.dumps(data, indent=2))


def _phase_table(overview: Any) -> Table:
    """Per phase: end step, configurations done / running / waiting / failed, the best."""
    fingerprint = overview.fingerprint
    table = Table(title=f"{overview.name}: {overview.agent} on {overview.dataset}")
    table.caption = (
        f"data: {fingerprint['train']['file']} sha256 {fingerprint['train']['sha256'][:12]}…"
        if fingerprint
        else "data: no fingerprint stored (workers do not check their files)"
    )
    for column in ("phase", "end step", "configs done", "running", "waiting", "failed", "best"):
        table.add_column(column, justify="right")
    for phase in overview.phases:
        if not phase.started:
            end = str(phase.end_step) if phase.end_step is not None else "calibrated"
            table.add_row(str(phase.phase), end, "not started", "", "", "", "")
            continue
        best = phase.best
        table.add_row(
            str(phase.phase),
            str(phase.end_step if phase.end_step is not None else ""),
            f"{phase.configs_done}/{phase.size}",
            str(phase.running),
            str(phase.waiting),
            str(phase.failed),
            f"config {best.config_index}: {best.value:.2f}" if best else "",
        )
    return table


def list_command(
    storage: str | None = StorageOption,
    artifacts: str | None = StoredOnlyArtifactsOption,
    as_json: bool = JsonOption,
) -> None:
    """List the landscapes in the storage: agent, dataset, phases done, design size, first trial's start."""
    from gcrl_hpo.analysis.overview import landscape_overview
    from gcrl_hpo.storage.rdb import open_storage
    from gcrl_hpo.storage.schema import list_landscapes

    with user_errors():
        rdb = open_storage(storage, create=False)
        summaries = [landscape_overview(rdb, name).summary() for name in list_landscapes(rdb)]
        if as_json:
            _print_json(summaries)
            return
        if not summaries:
            console.print("no landscapes in this storage yet (`gcrl-hpo run SPEC` creates one)")
            return
        table = Table(title="landscapes")
        for column in ("landscape", "agent", "dataset", "phases done", "configs", "first trial started"):
            table.add_column(column, justify="left" if column in ("landscape", "agent", "dataset") else "right")
        for item in summaries:
            started = item["first_start"][:19].replace("T", " ") if item["first_start"] else "–"
            table.add_row(
                item["name"], item["agent"], item["dataset"], f"{item['phases_done']}/{item['phases']}",
                str(item["design_size"]), started,
            )  # fmt: skip
        console.print(table)


def dashboard(
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    host: str = typer.Option("127.0.0.1", "--host"),
    port: int = typer.Option(8080, "--port"),
) -> None:
    """Serve optuna-dashboard on the storage with the artifact store (phase studies, trials, params, checkpoints)."""
    from optuna_dashboard import run_server

    from gcrl_hpo.storage.artifacts import open_artifact_store
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        rdb = open_storage(storage, create=False)
        console.print(f"optuna-dashboard on http://{host}:{port} (Ctrl-C stops it)")
        run_server(rdb, host=host, port=port, artifact_store=open_artifact_store(artifacts))


def calibrate_command(
    spec_path: Path = typer.Argument(..., help="Landscape spec (TOML) with [phases] calibrate = true."),
    storage: str | None = StorageOption,
    artifacts: str | None = StoredOnlyArtifactsOption,
) -> None:
    """Calibrate the phases: train the default configuration, take the last 95 %-of-final step, split it."""
    from gcrl_hpo.errors import GcrlHpoError
    from gcrl_hpo.landscape.spec import load_spec
    from gcrl_hpo.orchestration.calibration import calibrate
    from gcrl_hpo.storage.rdb import open_storage

    with user_errors():
        spec = load_spec(spec_path)
        if not spec.phases.calibrate:
            raise GcrlHpoError(f"{spec_path} gives its phase steps; set [phases] calibrate = true to calibrate them")
        rdb = open_storage(storage)

        def progress(step: int, total: int, success: float) -> None:
            console.print(f"step {step:>9,} / {total:,}: success {success:.3f}")

        steps = calibrate(spec, rdb, progress)
        console.print(f"phase end steps of {spec.name}: {steps} (stored in study {spec.name}/calibration)")
