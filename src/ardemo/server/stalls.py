"""Witnesses of a server process's own stalls: garbage collections and GIL / scheduling holds.

A frame waits for everything else its process does: a pause of the server process or of a
capture worker delays every headset there, and one past the page's send window (150 ms since the
oldest unanswered frame; until 2026-12-17 3 frames, 50 ms at 60 Hz) makes it skip frames. These
watchers name such pauses in the log (logger ``ardemo.server``, a warning each, with the Unix
time), so a skipped frame can be traced to its process and cause:

* :class:`GcPauseWatch` times every garbage collection (``gc.callbacks``, ~1 us each) and logs
  those over :data:`GC_SLOW_MS`. Always on once a process is set up (:func:`watch_stalls`).
* :class:`HoldWatch` is a thread that sleeps :data:`HOLD_TICK_S` at a time and logs every
  wake-up more than ``ARDEMO_STALL_WATCH_MS`` late: it needs the GIL to wake, so it sees a thread
  that kept the GIL (a long computation, a C call that does not release it), a process the
  kernel did not run, and a page fault on the way. Off unless that environment variable is set.
  It is a diagnostic, not free: ~200 wake-ups a second cost a few % of a core, and each one takes
  the GIL from the busy threads, so it lengthens the very tail it watches (16 headsets for 60 s,
  2026-12-17: p99 21-82 ms with it, 12-13 ms without). ``bench/live_load.py --stall-watch``
  sets it.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import os
import threading
import time

log = logging.getLogger("ardemo.server")

GC_SLOW_MS = 10.0
"""ms: a garbage collection that stalls the process this long is logged."""
HOLD_TICK_S = 0.005
"""s: the hold watcher's sleep between wake-ups."""
HOLD_ENV = "ARDEMO_STALL_WATCH_MS"
"""Environment variable: log wake-ups of the hold watcher later than this many ms (unset: off)."""


class GcPauseWatch:
    """Times every garbage collection of this process and logs the slow ones.

    ``pauses[g]`` counts collections of generation ``g``, ``worst_ms[g]`` is the longest (ms)."""

    def __init__(self, slow_ms: float = GC_SLOW_MS) -> None:
        self.slow_ms = slow_ms
        self.pauses = [0, 0, 0]
        self.worst_ms = [0.0, 0.0, 0.0]
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        ms = 1e3 * (time.perf_counter() - self._t0)
        g = int(info.get("generation", 0))
        self.pauses[g] += 1
        self.worst_ms[g] = max(self.worst_ms[g], ms)
        if ms >= self.slow_ms:
            log.warning("stall at unix %.3f: pid %d: garbage collection of generation %d took %.1f ms (%d objects collected)",
                        time.time() - ms / 1e3, os.getpid(), g, ms, info.get("collected", 0))


class HoldWatch(threading.Thread):
    """Logs every wake-up of a sleeping thread later than ``late_ms`` (see the module doc).
    ``holds`` = (unix time the hold began, ms) of each."""

    def __init__(self, late_ms: float) -> None:
        super().__init__(name="ardemo-hold-watch", daemon=True)
        self.late_s = late_ms / 1e3
        self.holds: list[tuple[float, float]] = []

    def run(self) -> None:
        last = time.perf_counter()
        while True:
            time.sleep(HOLD_TICK_S)
            now = time.perf_counter()
            late = now - last - HOLD_TICK_S
            if late > self.late_s:
                began = time.time() - (now - last)
                self.holds.append((began, 1e3 * late))
                log.warning("stall at unix %.3f: pid %d (%s): held %.1f ms", began, os.getpid(), multiprocessing.current_process().name, 1e3 * late)
            last = now


_gc_watch: GcPauseWatch | None = None
_hold_watch: HoldWatch | None = None


def watch_stalls() -> GcPauseWatch:
    """Install this process's :class:`GcPauseWatch` (once) and, where ``ARDEMO_STALL_WATCH_MS``
    is set, start its :class:`HoldWatch`; return the GC watch."""
    global _gc_watch, _hold_watch
    if _gc_watch is None:
        _gc_watch = GcPauseWatch()
        gc.callbacks.append(_gc_watch)
    raw = os.environ.get(HOLD_ENV, "").strip()
    if raw and _hold_watch is None:
        try:
            late_ms = float(raw)
        except ValueError:
            log.warning("%s=%r is not a number of milliseconds; the hold watcher stays off", HOLD_ENV, raw)
        else:
            _hold_watch = HoldWatch(late_ms)
            _hold_watch.start()
    return _gc_watch
