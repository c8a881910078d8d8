"""Where a stop signal may interrupt the storage: never inside a call, always between calls.

A process that stops on a signal (``gcrl_hpo.orchestration.stopping``) raises from its handler in the main thread.
Raised while a database driver waits for the server, the exception is turned into a driver error (psycopg reports
it as a failed query, Optuna as ``StorageInternalError``) and the stop shows up as a storage error with a traceback.
So the storage tells the stop mechanism where it is:

- :func:`in_storage_call` is true while this thread is inside a storage call: a signal handler then only records the
  stop;
- after each outermost storage call, and between the retries of a call riding out an outage, the storage calls the
  process's interrupt point (:func:`set_interrupt_point`), which raises the recorded stop where nothing is half done.

The storage layer knows nothing of what stops a process: the stop mechanism installs its interrupt point while its
signal handlers are installed, and removes it after.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["in_storage_call", "interrupt_point", "set_interrupt_point", "storage_call"]

_state = threading.local()
_interrupt: Callable[[], None] | None = None


def set_interrupt_point(hook: Callable[[], None] | None) -> Callable[[], None] | None:
    """Make ``hook`` the process's interrupt point (``None``: none); return the previous one. ``hook`` raises the stop
    it has recorded, if it may act on it now, and otherwise returns; it is called from any thread."""
    global _interrupt
    previous, _interrupt = _interrupt, hook
    return previous


def in_storage_call() -> bool:
    """Whether this thread is inside a storage call."""
    return getattr(_state, "depth", 0) > 0


def interrupt_point() -> None:
    """Call the process's interrupt point (a safe point between storage calls, or between retries)."""
    hook = _interrupt
    if hook is not None:
        hook()


@contextmanager
def storage_call() -> Iterator[None]:
    """One storage call: a signal within only records the stop, raised at the interrupt point after the outermost."""
    _state.depth = getattr(_state, "depth", 0) + 1
    try:
        yield
    finally:
        _state.depth -= 1
    if _state.depth == 0:
        interrupt_point()
