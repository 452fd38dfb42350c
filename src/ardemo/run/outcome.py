"""What one item of a job gave: its value, or the error it raised (kept as text, never raised).

Every executor runs an item through :func:`call_item`, in whatever process does the work, so a
failure in one item becomes an :class:`Outcome` with ``error`` set instead of sinking the job,
and nothing that crosses a process boundary has to be an exception that pickles.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Outcome:
    """The result of one item.

    Attributes:
        index: the item's position in the job (0-based).
        item: the item itself.
        value: what the function returned (None when it failed).
        error: ``"TypeName: message"`` when the function raised, else None.
        traceback: the formatted traceback of that error ("" when none).
        wall_s: wall-clock seconds the function ran, in its worker (s).
        worker: ``host:pid`` of the process that ran it.
    """

    index: int
    item: Any
    value: Any = None
    error: str | None = None
    traceback: str = ""
    wall_s: float = 0.0
    worker: str = ""

    @property
    def ok(self) -> bool:
        """The function returned (did not raise)."""
        return self.error is None


@dataclass(frozen=True)
class _Done:
    """What :func:`call_item` sends back from a worker (picklable: only plain values)."""

    value: Any
    error: str | None
    traceback: str
    wall_s: float
    worker: str


class Lost(str):
    """The sentence for an item whose worker died under it (the item itself may be innocent)."""


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def call_item(fn: Callable[[Any], Any], item: Any) -> _Done:
    """Run ``fn(item)`` and catch any ``Exception`` into the result (KeyboardInterrupt and
    SystemExit still stop the worker)."""
    t0 = time.perf_counter()
    try:
        value = fn(item)
    except Exception as e:  # noqa: BLE001 - the point: one item's failure is data, not a crash
        msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
        return _Done(None, f"{type(e).__name__}: {msg}" if msg else type(e).__name__, traceback.format_exc(), time.perf_counter() - t0, worker_name())
    return _Done(value, None, "", time.perf_counter() - t0, worker_name())


def outcome(index: int, item: Any, done: _Done) -> Outcome:
    """The :class:`Outcome` of ``item`` from what its worker sent."""
    return Outcome(index, item, done.value, done.error, done.traceback, done.wall_s, done.worker)


def failed(index: int, item: Any, error: str) -> Outcome:
    """An :class:`Outcome` for an item whose worker never answered (it died, or was lost)."""
    return Outcome(index, item, None, error, "", 0.0, "")
