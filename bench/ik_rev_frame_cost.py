"""Per-frame cost of the live capture path with ``FetchIK`` of a git revision vs the working tree.

``CaptureSession.step`` on the hand frames of synthetic demonstrations (as ``bench/frame_cost.py``
makes them), one fresh session per demonstration and implementation, the two alternating
demonstration by demonstration in this process so that a busy machine slows both alike. Prints
median / p99 microseconds per frame of each (wall clock and CPU time), the ratios working tree /
revision, and the IK position error of each (p99, max).

    .venv/bin/python bench/ik_rev_frame_cost.py [--rev main] [--episodes 3] [--repeats 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from frame_cost import calib, demos  # noqa: E402  (the same demonstrations)
from ik_streams import ik_class  # noqa: E402  (FetchIK of a revision)

from ardemo.capture.session import CaptureSession  # noqa: E402


def run(demo, make) -> tuple[list[float], list[float], list[float]]:
    """Seconds per ``step`` (wall clock and this thread's CPU time, which a busy machine does not
    inflate) and the IK position error (m) of each frame of ``demo``."""
    s = CaptureSession(task=demo.bench_task, calibration=calib(demo), scene=demo.scene, ik=make())
    s.start_recording()
    times, cpu, errs = [], [], []
    for f in demo.frames:
        t0, c0 = time.perf_counter(), time.thread_time()
        fb = s.step(f)
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        errs.append(fb.pos_error)
    s.stop_recording()
    return times, cpu, errs


def us(a: list[float], p: float) -> float:
    return 1e6 * float(np.percentile(a, p))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="main", help="git revision whose src/ardemo/robot/ik.py is the reference")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    makes = {"rev": ik_class(args.rev), "new": ik_class(None)}
    ds = demos(args.episodes)
    t: dict[str, list[float]] = {"rev": [], "new": []}
    c: dict[str, list[float]] = {"rev": [], "new": []}
    e: dict[str, list[float]] = {"rev": [], "new": []}
    for rep in range(args.repeats):
        for d in ds:
            for name in ("rev", "new") if rep % 2 == 0 else ("new", "rev"):
                ts, cs, es = run(d, makes[name])
                t[name] += ts
                c[name] += cs
                if rep == 0:
                    e[name] += es
    print(f"CaptureSession.step, {len(t['new'])} frames per implementation; us per frame (wall clock | CPU time)")
    for k, label in (("rev", f"ik.py at {args.rev}"), ("new", "working tree")):
        print(
            f"  {label:24s} median {us(t[k], 50):7.1f} | {us(c[k], 50):7.1f}   p99 {us(t[k], 99):8.1f} | {us(c[k], 99):8.1f}   "
            f"IK error p99 {1e3 * np.percentile(e[k], 99):.3f} mm, max {1e3 * max(e[k]):.2f} mm"
        )
    for label, d in (("wall clock", t), ("CPU time", c)):
        print(f"  working tree / {args.rev}, {label}: median {us(d['new'], 50) / us(d['rev'], 50):.2f}x, p99 {us(d['new'], 99) / us(d['rev'], 99):.2f}x")

if __name__ == "__main__":
    main()
