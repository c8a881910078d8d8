"""Environment worker processes: each owns a :class:`~gcrl_hpo.evaluation.lanes.LaneGroup` and advances it one
round per request from the main process (one pipe round trip per round)."""

from __future__ import annotations

import contextlib
import multiprocessing
import time
import traceback
from typing import Any

from gcrl_hpo.data.names import parse_dataset_name
from gcrl_hpo.evaluation.lanes import LaneGroup

__all__ = ["WorkerError", "WorkerPool"]


def _worker_main(conn: Any, dataset_name: str, env_kwargs: dict[str, Any]) -> None:
    """Worker process loop: serve ``build`` / ``advance`` / ``task_names`` / ``close`` requests over ``conn``."""
    group = LaneGroup(parse_dataset_name(dataset_name), env_kwargs)
    try:
        while True:
            try:
                request = conn.recv()
            except EOFError:
                return
            command, args = request
            if command == "close":
                return
            try:
                conn.send(("ok", getattr(group, command)(*args)))
            except BaseException:  # noqa: BLE001 - forwarded to the main process
                conn.send(("error", traceback.format_exc()))
    finally:
        group.close()


class WorkerError(RuntimeError):
    """An environment worker process failed; the message carries its traceback."""


class WorkerPool:
    """``n`` spawned worker processes, each with its own :class:`LaneGroup`; lane ``i`` lives in worker ``i % n``."""

    def __init__(self, num_workers: int, dataset_name: str, env_kwargs: dict[str, Any], context: str):
        ctx = multiprocessing.get_context(context)
        self.conns = []
        self.processes = []
        for _ in range(num_workers):
            parent, child = ctx.Pipe()
            process = ctx.Process(target=_worker_main, args=(child, dataset_name, env_kwargs), daemon=True)
            process.start()
            child.close()
            self.conns.append(parent)
            self.processes.append(process)

    def __len__(self) -> int:
        return len(self.conns)

    def request(self, requests: dict[int, tuple[str, tuple]]) -> dict[int, Any]:
        """Send each worker its request, then collect the replies (workers run concurrently)."""
        try:
            for worker, request in requests.items():
                self.conns[worker].send(request)
            answers = {worker: self.conns[worker].recv() for worker in requests}
        except (EOFError, OSError) as exc:
            raise WorkerError(f"an environment worker died ({exc!r}); see its output above") from exc
        replies = {}
        for worker, (status, payload) in answers.items():
            if status != "ok":
                raise WorkerError(f"environment worker {worker} failed:\n{payload}")
            replies[worker] = payload
        return replies

    def close(self, wait: float = 1.0) -> None:
        """Ask every worker to close its lanes and exit; one still busy after ``wait`` seconds in all (mid-round, or
        blocked sending a reply nobody will read after an interrupted request) is terminated, then killed."""
        for conn in self.conns:
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("close", ()))
        deadline = time.monotonic() + wait
        for process in self.processes:
            process.join(timeout=max(0.0, deadline - time.monotonic()))
        for process in self.processes:
            if process.is_alive():
                process.terminate()
                process.join(timeout=1.0)
            if process.is_alive():
                process.kill()
                process.join()
        for conn in self.conns:
            conn.close()
        self.conns, self.processes = [], []
