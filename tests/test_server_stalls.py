"""The server's stall witnesses (ardemo.server.stalls) see what they claim to see."""

from __future__ import annotations

import gc
import logging
import sys
import time

from ardemo.server.stalls import GcPauseWatch, HoldWatch


def test_gc_watch_times_every_collection_and_logs_the_slow_ones(caplog):
    watch = GcPauseWatch(slow_ms=0.0)
    gc.callbacks.append(watch)
    try:
        junk = [[i] for i in range(200_000)]  # tracked objects for the full collection to scan
        with caplog.at_level(logging.WARNING, logger="ardemo.server"):
            gc.collect()
        del junk
    finally:
        gc.callbacks.remove(watch)
    assert watch.pauses[2] >= 1 and watch.worst_ms[2] > 0.0
    assert any("garbage collection of generation 2" in r.getMessage() for r in caplog.records)


def test_hold_watch_sees_a_thread_that_keeps_the_gil():
    watch = HoldWatch(late_ms=30.0)
    watch.start()
    time.sleep(0.02)
    old = sys.getswitchinterval()
    sys.setswitchinterval(1.0)  # this thread keeps the GIL while it computes
    try:
        t0, u0 = time.perf_counter(), time.time()
        while time.perf_counter() - t0 < 0.12:
            pass
    finally:
        sys.setswitchinterval(old)
    time.sleep(0.05)
    began, ms = max(watch.holds, key=lambda h: h[1])
    assert ms > 60.0 and u0 - 0.05 <= began <= u0 + 0.05  # the hold, and when it began
