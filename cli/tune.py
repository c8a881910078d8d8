"""``gcrl-hpo tune``: phase-wise hyperparameter optimisation of a spec with a ``[tuning]`` table."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from gcrl_hpo.cli.console import console, user_errors
from gcrl_hpo.cli.landscape import (
    ArtifactsOption,
    DatasetDirOption,
    DeviceOption,
    MembersOption,
    StorageOption,
    _report_stopped,
    execution_from_options,
    landscape_table,
)
from gcrl_hpo.orchestration.events import Event, PhaseOpened, TrialsClaimed, TrialsCompleted, TrialsProposed

if TYPE_CHECKING:
    from gcrl_hpo.landscape.spec import LandscapeSpec


def tune_command(
    spec_path: Path = typer.Argument(..., exists=False, help="Tuning spec (TOML) with a [tuning] table."),
    storage: str | None = StorageOption,
    artifacts: str | None = ArtifactsOption,
    compile: bool = typer.Option(False, "--compile/--no-compile", help="torch.compile the batched step."),
    dataset_dir: str | None = DatasetDirOption,
    device: str | None = DeviceOption,
    members_per_worker: int | None = MembersOption,
) -> None:
    """Tune SPEC phase by phase with its [tuning] sampler; create or resume the study and drive it to the end.

    Each phase is one Optuna study (<name>/phase-<i>). The sampler proposes members_per_worker / seeds configurations
    at a time (constant liar), and this process trains each batch as one model. With promotion = "halving" the next
    phase continues the top 1/reduction configurations from their own checkpoints; with "best" it proposes new ones
    from the best trial's checkpoints. Run the same command on other machines (same --storage) to tune in parallel;
    a killed tuner's trials return to the queue and resume from their snapshots."""
    from gcrl_hpo.analysis.publish import PhasePublisher
    from gcrl_hpo.orchestration.stopping import WorkerStopped, exit_at_once, stop_on_signals
    from gcrl_hpo.orchestration.tuning import tune

    with user_errors():
        spec = _load_tuning_spec(spec_path)
        start = time.perf_counter()
        try:
            with stop_on_signals():
                execution = execution_from_options(dataset_dir, device, members_per_worker, compile)
                tune(
                    spec,
                    storage,
                    artifacts,
                    on_event=_print_event,
                    execution=execution,
                    on_phase_complete=PhasePublisher(artifacts),
                )
        except WorkerStopped as stopped:
            _report_stopped(stopped)
            exit_at_once(stopped.exit_code)
        _print_tuned(storage, spec.name, start)


def _load_tuning_spec(spec_path: Path) -> LandscapeSpec:
    """The spec at ``spec_path``, refused (naming `gcrl-hpo run`) if it has no [tuning] table."""
    from gcrl_hpo.landscape.spec import load_spec

    spec = load_spec(spec_path)
    if spec.tuning is None:
        raise typer.BadParameter(
            f"{spec_path} has no [tuning] table: it is a landscape spec (run it with `gcrl-hpo run`)",
            param_hint="SPEC_PATH",
        )
    return spec


def _print_event(event: Event) -> None:
    """One line per proposed, claimed and completed batch of trials, and a heading per phase opened."""
    match event:
        case TrialsProposed(phase=phase, trials=trials):
            console.print(f"phase {phase}: proposed trials {trials}")
        case TrialsClaimed(phase=phase, trials=trials):
            console.print(f"phase {phase}: training trials {trials}")
        case TrialsCompleted(phase=phase, trials=trials):
            console.print(f"phase {phase}: completed trials {trials}")
        case PhaseOpened(phase=phase):
            console.print(f"[bold]phase {phase}[/]")


def _print_tuned(storage: str | None, name: str, start: float) -> None:
    """The finished study's landscape table and how long the tuning took since ``start``."""
    from gcrl_hpo.storage.rdb import open_storage

    console.print()
    console.print(landscape_table(open_storage(storage, create=False), name))
    console.print(
        f"tuning study {name} complete in {time.perf_counter() - start:.0f} s "
        f"(`gcrl-hpo report {name}` for the incumbent trajectory)"
    )
