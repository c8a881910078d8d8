"""Stopping a worker cleanly: a process-wide stop request, and SIGTERM / SIGHUP / SIGINT turned into one.

A batch scheduler stops a job with a signal (SLURM sends SIGTERM at preemption and at the time limit, or earlier with
``#SBATCH --signal=TERM@120``; a closed terminal sends SIGHUP). A worker that is stopped gives its claimed trials back
at once (``storage.trial_queue.release_trials``) instead of leaving them to go stale, and during training it first
writes a snapshot of their training state, so the trials' next worker resumes from there
(:mod:`gcrl_hpo.orchestration.worker`).

- :data:`STOP` is the process's :class:`StopRequest`. Anything may call ``STOP.request(reason)`` (a signal handler,
  a launcher thread that sees the time limit coming): the request is recorded once, with the time it was made.
- :func:`stop_on_signals` installs handlers (default SIGTERM, SIGHUP and SIGINT: Ctrl-C stops as cleanly; a second
  Ctrl-C raises :class:`KeyboardInterrupt` at once) that request the stop, and restores the
  previous handlers afterwards. Outside a :meth:`StopRequest.deferred` section the handler also raises
  :class:`WorkerStopped` in the main thread at once (idle polling, evaluation, uploads: the claimed trials are then
  released by the code that claimed them); inside one (the training loop, a release in progress) it only records the
  request, and the training loop notices it at its next step boundary, snapshots, and raises :class:`WorkerStopped`.
  Inside a storage call it also only records the request: the storage raises it right after the call (or between
  the retries of an outage), never inside the database driver (:mod:`gcrl_hpo.storage.interruption`).
- A request made from another thread while the main thread is outside a deferred section is delivered to the main
  thread as one of the handled signals (``signal.pthread_kill``) when :func:`stop_on_signals` is active, so it also
  stops an evaluation at once; without handlers it is seen at the next step boundary or poll.

:class:`WorkerStopped` derives from :class:`BaseException` (like :class:`KeyboardInterrupt`): ``except Exception``
blocks never swallow it. Its :attr:`~WorkerStopped.exit_code` is 128 + the signal number (143 for SIGTERM, 129 for
SIGHUP, 130 for SIGINT; 143 for a request without a signal), what a shell reports for a process killed by that signal.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

from gcrl_hpo.storage.interruption import in_storage_call, set_interrupt_point

__all__ = [
    "DEFAULT_SIGNALS",
    "RELEASE_WITHIN_ENV",
    "RELEASE_WITHIN_SECONDS",
    "STOP",
    "StopRequest",
    "WorkerStopped",
    "exit_at_once",
    "stop_on_signals",
]

#: The signals :func:`stop_on_signals` turns into a stop request by default.
DEFAULT_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
#: Seconds after a stop request within which a worker has given its trials back (a snapshot written on the way out
#: must fit in what is left of them).
RELEASE_WITHIN_SECONDS = 5.0
#: Environment variable overriding :data:`RELEASE_WITHIN_SECONDS` for :data:`STOP` (e.g. 90 under SLURM's
#: ``--signal=TERM@120``, so that a large batch still writes its last snapshot before it lets go of its trials).
RELEASE_WITHIN_ENV = "GCRL_HPO_RELEASE_WITHIN"


class WorkerStopped(BaseException):  # noqa: N818 - an exit request like KeyboardInterrupt, not an error
    """The worker was asked to stop (a signal or :meth:`StopRequest.request`); its claimed trials are released.

    Attributes:
        reason: why (e.g. ``"SIGTERM"``).
        signum: the signal number, ``None`` for a programmatic request.
        released: the numbers of the trials given back on the way out (filled in by the worker loop).
        completed: trials the worker completed before it stopped (filled in by ``run_worker``).
    """

    def __init__(self, reason: str, signum: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.signum = signum
        self.released: list[int] = []
        self.completed = 0

    @property
    def exit_code(self) -> int:
        """128 + the signal number (143 for SIGTERM, 129 for SIGHUP); 143 without a signal."""
        return 128 + int(self.signum if self.signum is not None else signal.SIGTERM)


class StopRequest:
    """A stop request: set once (by :meth:`request`), read by the worker loop at safe points.

    Thread-safe; :meth:`request` may be called from any thread or a signal handler.
    """

    def __init__(self, release_within: float = RELEASE_WITHIN_SECONDS) -> None:
        self.release_within = float(release_within)
        self._event = threading.Event()
        # Reentrant: a signal handler (main thread) may interrupt the main thread inside a locked section.
        self._lock = threading.RLock()
        self._reason: str | None = None
        self._signum: int | None = None
        self._requested_at: float | None = None
        self._defer_depth = 0
        self._raised = False
        self._installed: list[int] = []  # the signals whose handler is this request's (stop_on_signals)

    # ------------------------------------------------------------------ the request

    def request(self, reason: str = "stop requested", signum: int | None = None) -> bool:
        """Ask the worker to stop; ``True`` for the first request (later ones keep the first reason).

        From a thread other than the main thread, while :func:`stop_on_signals` is active and the main thread is
        outside a deferred section, the main thread is interrupted at once (as by a signal)."""
        with self._lock:
            first = self._requested_at is None
            if first:
                self._reason = reason
                self._signum = signum
                self._requested_at = time.monotonic()
                self._event.set()
        if first and threading.current_thread() is not threading.main_thread() and not self._defer_depth:
            # Delivered to the main thread like one of our signals (only through a handler of this request).
            ours = [s for s in self._installed if signal.getsignal(s) == self._on_signal]
            if ours:  # a real signal to the main thread: it also wakes a blocking call (sleep, I/O)
                signal.pthread_kill(threading.main_thread().ident, ours[0])
        return first

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    @property
    def reason(self) -> str | None:
        return self._reason

    @property
    def signum(self) -> int | None:
        return self._signum

    @property
    def seconds_since(self) -> float:
        """Seconds since the request (0 before it)."""
        return 0.0 if self._requested_at is None else time.monotonic() - self._requested_at

    @property
    def seconds_left(self) -> float:
        """Seconds left of :attr:`release_within` since the request (all of it before a request)."""
        return self.release_within - self.seconds_since

    def error(self) -> WorkerStopped:
        """The :class:`WorkerStopped` that this request raises."""
        self._raised = True
        return WorkerStopped(self._reason or "stop requested", self._signum)

    def check(self) -> None:
        """Raise :class:`WorkerStopped` if a stop was requested."""
        if self.requested:
            raise self.error()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, waking at a request; ``True`` if a stop was requested."""
        return self._event.wait(max(0.0, seconds))

    def clear(self) -> None:
        """Forget the request (a new worker loop in the same process, tests)."""
        with self._lock:
            self._event.clear()
            self._reason = self._signum = self._requested_at = None
            self._raised = False

    # ------------------------------------------------------------------ where a signal may not raise

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Within the block, a signal only records the request (the block's code checks it at safe points)."""
        with self._lock:
            self._defer_depth += 1
        try:
            yield
        finally:
            with self._lock:
                self._defer_depth -= 1

    @property
    def deferring(self) -> bool:
        return self._defer_depth > 0

    def _on_signal(self, signum: int, frame: Any) -> None:
        if signum == signal.SIGINT and self.requested:
            raise KeyboardInterrupt  # Ctrl-C a second time: stop now, whatever is half done
        # A programmatic request from another thread arrives here too (pthread_kill): it keeps its own reason.
        self.request(signal.Signals(signum).name, signum)
        if self.deferring or self._raised:
            return  # the deferred code checks the request itself; or already on the way out (releasing)
        if in_storage_call():
            return  # raised by the storage at its next interrupt point, not inside the driver
        raise self.error()

    def _interrupt_point(self) -> None:
        """The storage's interrupt point (``storage.interruption``): raise a stop recorded during a storage call,
        outside deferred sections, in the main thread (where the signal handlers would have raised it)."""
        if (
            self.requested
            and not self.deferring
            and not self._raised
            and threading.current_thread() is threading.main_thread()
        ):
            raise self.error()


def _release_within_from_env() -> float:
    text = os.environ.get(RELEASE_WITHIN_ENV, "").strip()
    try:
        value = float(text) if text else RELEASE_WITHIN_SECONDS
    except ValueError:
        return RELEASE_WITHIN_SECONDS
    return value if value > 0 else RELEASE_WITHIN_SECONDS


#: The process's stop request (what :func:`stop_on_signals` sets and every :class:`WorkerContext` reads by default).
STOP = StopRequest(_release_within_from_env())


@contextmanager
def stop_on_signals(signals: Iterable[int] = DEFAULT_SIGNALS, stop: StopRequest | None = None) -> Iterator[StopRequest]:
    """Within the block, ``signals`` request ``stop`` (default :data:`STOP`); see the module docstring.

    The previous handlers are restored on exit. A signal the process ignores (``nohup``'s SIGHUP, SIGINT in a job
    started in the background) stays ignored. Handlers can be installed from the main thread only; elsewhere this is
    a no-op that still yields the request (a thread's worker then stops at programmatic requests only).
    """
    stop = STOP if stop is None else stop
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {}
    previous_point = set_interrupt_point(stop._interrupt_point)
    try:
        for signum in signals:
            if signal.getsignal(signum) == signal.SIG_IGN:
                continue  # started ignoring it (nohup's SIGHUP, a background job's SIGINT): it stays ignored
            previous[signum] = signal.signal(signum, stop._on_signal)
            stop._installed.append(signum)
        yield stop
    finally:
        for signum, handler in previous.items():
            stop._installed.remove(signum)
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        set_interrupt_point(previous_point)


def exit_at_once(code: int) -> NoReturn:
    """End the process now with exit ``code``, its output flushed and the interpreter's teardown skipped (with torch
    loaded that teardown takes seconds, which a scheduler's stop budget pays for). For a process stopped by a signal,
    once its trials are released and everything is written."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
