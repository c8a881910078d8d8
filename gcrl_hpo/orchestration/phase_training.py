"""The training loop of one phase job: steps with progress, learning curves, timed snapshots and stop checks.

:func:`train_steps` runs a :class:`~gcrl_hpo.training.train.MemberTrainer` from one step to the phase's end step,
recording its curves and reporting progress; a :class:`SnapshotClock` hands the trainer to its writer every so many
seconds of wall time, and once more when a stop request arrives and there is time for it. Snapshots and stop checks
happen at step boundaries only, so a snapshot is always a consistent state.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from gcrl_hpo.orchestration.stopping import StopRequest
from gcrl_hpo.training.curves import curve_every
from gcrl_hpo.training.train import MemberTrainer

#: Seconds kept free for the release itself when deciding whether a last snapshot fits after a stop request.
RELEASE_MARGIN_SECONDS = 1.5


@dataclass
class SnapshotClock:
    """When the training loop snapshots: every ``seconds`` of wall time, and once more on a stop if there is time."""

    write: Callable[[MemberTrainer, int], None]
    seconds: float
    last_time: float = field(default_factory=time.monotonic)
    last_step: int | None = None
    duration: float | None = None

    def due(self) -> bool:
        return time.monotonic() - self.last_time >= self.seconds

    def fits(self, stop: StopRequest) -> bool:
        return self.duration is None or self.duration <= stop.seconds_left - RELEASE_MARGIN_SECONDS

    def take(self, trainer: MemberTrainer, step: int) -> None:
        if step == self.last_step:
            return
        start = time.monotonic()
        self.write(trainer, step)
        self.last_time = time.monotonic()
        self.duration = self.last_time - start
        self.last_step = step


def train_steps(
    trainer: MemberTrainer,
    first_step: int,
    end_step: int,
    start_step: int,
    on_progress: Callable[[int, int], None] | None,
    clock: SnapshotClock | None,
    stop: StopRequest | None,
) -> None:
    """Steps ``first_step`` + 1 … ``end_step``, with progress, snapshots and stop checks at step boundaries."""
    total = end_step - start_step
    steps = end_step - first_step
    if steps <= 0:
        return
    log_every = max(1, min(100, total // 50))
    every = curve_every(total)
    with stop.deferred() if stop is not None else contextlib.nullcontext():
        if stop is not None:
            stop.check()
        for k in range(1, steps + 1):
            info = trainer.step()
            step = first_step + k
            done = step - start_step
            if done % every == 0 or step == end_step:
                trainer.curves.record(step, info)
            if on_progress is not None and (done % log_every == 0 or step == end_step):
                on_progress(done, total)
            if stop is not None and stop.requested:
                if clock is not None and clock.fits(stop):
                    clock.take(trainer, step)
                raise stop.error()
            if clock is not None and clock.due():
                clock.take(trainer, step)
