"""What a wake-up costs: the same work done back to back and paced (sleeping between pieces).

On a virtual machine a process that sleeps between frames pays for each wake-up (caches, TLB and
branch predictors refilled, the vCPU woken), on top of the work itself. The live server's
processes sleep between frames: a headset in a capture worker wakes three processes per frame
(the server process twice, its worker once). This bench measures that tax in two ways, each
back to back and paced in the same process, alternating, and prints the ratio paced / back to
back:

* ``loop``: a fixed piece of numpy and Python work (~0.5 ms), paced by sleeping
  ``--sleep-ms`` (2.7 ms: a worker with 6 headsets at 60 Hz) between pieces;
* ``worker``: 6 recording capture sessions in one worker process (``server.workers``), stepped
  with the hand frames of ``bench/live_load.py`` back to back, then paced at 60 Hz (the worker's
  CPU time from ``/proc``, per frame).

    .venv/bin/python bench/wake_cost.py [--rounds 2] [--sleep-ms 2.7] [--frames 900]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_load import HZ, frame_payloads  # noqa: E402  (the load bench's hand frames)

SESSIONS = 6


def _work(a: np.ndarray) -> float:
    s = 0.0
    for _ in range(40):
        s += float((a @ a).sum()) + sum(range(200))
    return s


def loop_cost(paced: bool, n: int, sleep_s: float) -> float:
    """CPU microseconds per piece of work (this process, all threads)."""
    a = np.random.default_rng(0).random((64, 64))
    c0 = time.process_time()
    for _ in range(n):
        _work(a)
        if paced:
            time.sleep(sleep_s)
    return 1e6 * (time.process_time() - c0) / n


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        v = f.read().rsplit(")", 1)[1].split()
    return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")


async def _worker_cost(paced: bool, n: int) -> float:
    """Worker CPU microseconds per frame for SESSIONS recording sessions in one worker."""
    from ardemo.hands.calibration import default_headset_calibration
    from ardemo.server import protocol as P
    from ardemo.server.sessions import SessionSpec
    from ardemo.server.workers import RemoteSession, SessionWorkers

    workers = SessionWorkers(1, Path(tempfile.mkdtemp(prefix="ardemo-wake-")) / "ds")
    await workers.start()
    try:
        pid = workers.workers[0].proc.pid
        cal = default_headset_calibration()
        sessions = [await RemoteSession.open(workers, f"s{k}", SessionSpec(task="reach3", source="webxr", device=f"wake-{k}", calibration=cal))
                    for k in range(SESSIONS)]
        frames = []
        for k in range(SESSIONS):
            pay = frame_payloads(k)
            frames.append([P.parse_message(P.decode(pay[i % len(pay)] % (i, i / HZ))).frame for i in range(n + 60)])
        for s in sessions:
            await s.start_recording()
        for i in range(60):  # warm-up, not measured
            await asyncio.gather(*(s.step(frames[k][i]) for k, s in enumerate(sessions)))
        c0, t0 = _cpu_s(pid), time.perf_counter()
        for i in range(n):
            await asyncio.gather(*(s.step(frames[k][60 + i]) for k, s in enumerate(sessions)))
            if paced:
                await asyncio.sleep(max(0.0, t0 + (i + 1) / HZ - time.perf_counter()))
        cpu = _cpu_s(pid) - c0
        for s in sessions:
            await s.stop_recording()
        return 1e6 * cpu / (SESSIONS * n)
    finally:
        await workers.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="alternating back-to-back / paced rounds of each")
    ap.add_argument("--sleep-ms", type=float, default=2.7, help="the loop's sleep between pieces when paced")
    ap.add_argument("--pieces", type=int, default=1500, help="pieces of work per loop run")
    ap.add_argument("--frames", type=int, default=900, help="frames per session per worker run (paced: 15 s at 60 Hz)")
    args = ap.parse_args()
    res: dict[str, list[float]] = {k: [] for k in ("loop fast", "loop paced", "worker fast", "worker paced")}
    for r in range(args.rounds):
        res["loop fast"].append(loop_cost(False, args.pieces, args.sleep_ms / 1e3))
        res["loop paced"].append(loop_cost(True, args.pieces, args.sleep_ms / 1e3))
        res["worker fast"].append(asyncio.run(_worker_cost(False, args.frames)))
        res["worker paced"].append(asyncio.run(_worker_cost(True, args.frames)))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.0f} us" for k, v in res.items()), flush=True)
    for what in ("loop", "worker"):
        fast, paced = np.median(res[f"{what} fast"]), np.median(res[f"{what} paced"])
        unit = "piece of work" if what == "loop" else f"frame ({SESSIONS} sessions in one worker)"
        print(f"{what}: {fast:.0f} us back to back, {paced:.0f} us paced per {unit} (CPU, medians of {args.rounds}): "
              f"paced / back to back {paced / fast:.2f}x, +{paced - fast:.0f} us")


if __name__ == "__main__":
    main()
