"""Replay success of synthetic demonstrations, raw and processed, in both judges.

    .venv/bin/python bench/replay_success.py --n 50 --seed 0 --out /tmp/replay-bench

Records ``n`` demonstrations per task with the synthetic demonstrator (default noise, through the
live CaptureSession), processes them with the paper's key-pose downsampling (``--method``), and
replays raw and processed episodes in our joint-driven env (``ardemo``) and in the stock
gymnasium-robotics envs (``gymnasium``). Prints one table (success rate, mean final distance, worst
tracking error) and, with ``--json``, writes every per-episode result. Existing datasets under
``--out`` are reused (delete the folder to start over).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.processing import process_dataset
from ardemo.sim import replay_dataset

TASKS = ("reach3", "push", "pick_place")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="demonstrations per task")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-replay-bench"))
    ap.add_argument("--method", default="paper", help="processing method (ardemo process --method)")
    ap.add_argument("--json", type=Path, default=None, help="write per-episode results here")
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    console = Console(width=160)
    tasks = [t for t in args.tasks.split(",") if t]

    raw = Dataset.open_or_create(args.out / "raw")
    t0 = time.perf_counter()
    for task in tasks:
        have = len(raw.ids(task=task))
        if have < args.n:
            synthesize_dataset(raw, task, args.n - have, seed=args.seed, start_index=have)
    console.print(f"recorded: {len(raw.ids())} raw episodes ({time.perf_counter() - t0:.0f} s)")
    proc_path = args.out / f"processed-{args.method}"
    if not proc_path.exists():
        t0 = time.perf_counter()
        process_dataset(raw, Dataset.create(proc_path), args.method)
        console.print(f"processed with {args.method} ({time.perf_counter() - t0:.0f} s)")
    proc = Dataset.open(proc_path)

    results = []
    for label, ds in (("raw", raw), (f"processed ({args.method})", proc)):
        for task in tasks:
            ids = ds.ids(task=task)[: args.n]
            t0 = time.perf_counter()
            rs = replay_dataset(ds, judge="both", ids=ids)
            wall = time.perf_counter() - t0
            for r in rs:
                results.append((label, r))
            console.print(f"replayed {label} {task}: {len(ids)} episodes, both judges, {wall:.0f} s")

    table = Table(title=f"replay success, {args.n} synthetic demonstrations per task (seed {args.seed}, default noise)")
    for c in ("episodes", "task", "judge", "n", "success", "mean final dist mm", "max final dist mm", "worst grip tracking mm", "samples (mean)"):
        table.add_column(c, justify="left" if c in ("episodes", "task", "judge") else "right")
    rows = []
    for label in dict.fromkeys(lbl for lbl, _ in results):
        for task in tasks:
            for judge in ("ardemo", "gymnasium"):
                rs = [r for lbl, r in results if lbl == label and r.task == task and r.judge == judge]
                if not rs:
                    continue
                ok = sum(r.success for r in rs)
                d = np.array([r.final_distance for r in rs])
                row = {
                    "episodes": label, "task": task, "judge": judge, "n": len(rs), "successes": ok, "success_rate": ok / len(rs),
                    "mean_final_distance_m": float(d.mean()), "max_final_distance_m": float(d.max()),
                    "worst_grip_error_m": float(max(r.max_grip_error for r in rs)), "mean_samples": float(np.mean([r.n_samples for r in rs])),
                    "failures": [r.episode for r in rs if not r.success],
                }
                rows.append(row)
                table.add_row(label, task, judge, str(len(rs)), f"{ok / len(rs):.0%} ({ok})", f"{1000 * d.mean():.1f}",
                              f"{1000 * d.max():.1f}", f"{1000 * row['worst_grip_error_m']:.1f}", f"{row['mean_samples']:.0f}")
    console.print(table)
    for row in rows:
        if row["failures"]:
            console.print(f"failures ({row['episodes']}, {row['task']}, {row['judge']}): {', '.join(row['failures'])}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": rows, "episodes": [{"episodes": lbl, **r.to_dict()} for lbl, r in results]}, indent=1))
        console.print(f"results written to {args.json}")


if __name__ == "__main__":
    main()
