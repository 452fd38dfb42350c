"""Two executors on this machine: in this process, and a pool of local worker processes."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from .base import Executor
from .outcome import Lost, _Done, call_item


def cpu_count() -> int:
    """Cores this process may run on (the default number of workers)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class InlineExecutor(Executor):
    """Runs every item in this process, one after the other (no start-up cost, easy to debug)."""

    kind = "inline"

    def __init__(self) -> None:
        super().__init__(1)

    def describe(self) -> str:
        return "in this process"

    @property
    def window(self) -> int:
        return 1

    def _submit(self, fn: Any, item: Any) -> Any:
        return _Thunk(fn, item)

    def _wait(self, handles: list[Any]) -> list[tuple[Any, _Done | str]]:
        h = handles[0]
        return [(h, call_item(h.fn, h.item))]


class _Thunk:
    __slots__ = ("fn", "item")

    def __init__(self, fn: Any, item: Any) -> None:
        self.fn, self.item = fn, item


def _worker_init() -> None:
    """Local workers ignore Ctrl-C: the parent cancels the job and stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessExecutor(Executor):
    """A pool of ``workers`` local processes (started with ``start_method``, default ``spawn``:
    no state of this process, threads included, leaks into the workers).

    A worker that dies (a crash in native code, os._exit) fails the items that were in flight
    with a sentence saying so, and a fresh pool takes the rest of the job.
    """

    kind = "processes"

    def __init__(self, workers: int, start_method: str = "spawn") -> None:
        super().__init__(workers)
        self._ctx = mp.get_context(start_method)
        self._pool: ProcessPoolExecutor | None = None

    @property
    def window(self) -> int:
        """One item per worker: nothing waits in the pool's queue, so a dying worker takes down
        only the items that were running."""
        return self.workers

    def describe(self) -> str:
        return f"on {self.workers} local worker process{'es' if self.workers != 1 else ''}"

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx, initializer=_worker_init)
        return self._pool

    def _submit(self, fn: Any, item: Any) -> Future:
        try:
            return self._get_pool().submit(call_item, fn, item)
        except BrokenProcessPool:
            self._drop_pool()
            return self._get_pool().submit(call_item, fn, item)

    def _wait(self, handles: list[Any]) -> list[tuple[Any, _Done | str]]:
        finished, _ = wait_futures(handles, return_when=FIRST_COMPLETED)
        out: list[tuple[Any, _Done | str]] = []
        broken = False
        for f in finished:
            exc = f.exception()
            if exc is None:
                out.append((f, f.result()))
            else:
                broken = broken or isinstance(exc, BrokenProcessPool)
                why = Lost("a worker process died while this item ran (twice)") if isinstance(exc, BrokenProcessPool) else f"{type(exc).__name__}: {exc}"
                out.append((f, why))
        if broken:
            self._drop_pool()
        return out

    def _cancel(self, handles: list[Any]) -> None:
        for f in handles:
            f.cancel()
        self._terminate()

    def _drop_pool(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _terminate(self) -> None:
        """Stop the workers now (by their PIDs), then reap them."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        super().close()
