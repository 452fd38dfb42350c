"""The same generate+validate job in this process, on 2 local worker processes and on Ray (2 CPUs).

    .venv/bin/python bench/fanout.py --n 200 --out /tmp/ardemo-fanout [--json results.json]

One synthetic human demonstration per task is the source; ``--n`` demonstrations are generated
in all (split over the three sources, interleaved), each validated in both judges and by DTW and
written into a fresh dataset per run. Prints the wall times and the ratios against the
in-process run measured here, in this process: speed-up of 2 workers (goal >= 1.7x on 2 cores)
and Ray relative to the pool once Ray is started (goal: within 15 %). Ray's start is timed on its
own. The per-episode cost (in-process s / episode) feeds docs/scale.md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.generate import generate_dataset
from ardemo.run import make_executor

TASKS = ("reach3", "push", "pick_place")


def run(src: Dataset, out_dir: Path, n_per_source: int, ex) -> tuple[float, int, int]:
    """Wall seconds, episodes generated, valid ones."""
    shutil.rmtree(out_dir, ignore_errors=True)
    with Dataset.create(out_dir) as out:
        t = time.perf_counter()
        rep = generate_dataset(src, out, n_per_source, seed=0, executor=ex)
        wall = time.perf_counter() - t
        assert len(out) == len(rep.results), "every generated episode lands in the one dataset"
    return wall, len(rep.results), sum(r.valid for r in rep.results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="demonstrations to generate in all (a multiple of 3)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-fanout"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--skip-ray", action="store_true")
    args = ap.parse_args()
    console = Console()
    per_source = max(1, round(args.n / len(TASKS)))
    shutil.rmtree(args.out, ignore_errors=True)
    src = Dataset.create(args.out / "human")
    for task in TASKS:
        synthesize_dataset(src, task, 1, seed=0)
    rows = []
    with make_executor(workers=1) as ex:
        t_in, n_in, v_in = run(src, args.out / "inline", per_source, ex)
    rows.append(("in this process", t_in, n_in, v_in, 1.0))
    console.print(f"in-process: {t_in:.1f} s for {n_in} ({t_in / n_in:.2f} s/episode)")
    with make_executor(workers=args.workers) as ex:
        t_pool, n_pool, v_pool = run(src, args.out / "pool", per_source, ex)
    rows.append((f"{args.workers} local workers", t_pool, n_pool, v_pool, t_in / t_pool))
    console.print(f"pool: {t_pool:.1f} s")
    t_ray = t_ray_start = None
    if not args.skip_ray:
        t0 = time.perf_counter()
        with make_executor(workers=args.workers, ray="local") as ex:
            t_ray_start = time.perf_counter() - t0
            t_ray, n_ray, v_ray = run(src, args.out / "ray", per_source, ex)
        rows.append((f"Ray, {args.workers} CPUs (started in {t_ray_start:.1f} s, not counted)", t_ray, n_ray, v_ray, t_in / t_ray))
    table = Table(title=f"generate + validate {n_in} demonstrations (same job, same seeds)")
    for c in ("where", "wall s", "episodes", "valid", "s / episode", "speed-up vs in-process"):
        table.add_column(c, justify="left" if c == "where" else "right")
    for where, wall, n, v, speed in rows:
        table.add_row(where, f"{wall:.1f}", str(n), f"{v / n:.0%}", f"{wall / n:.2f}", f"{speed:.2f}x")
    console.print(table)
    console.print(f"2 workers vs in-process: {t_in / t_pool:.2f}x (goal >= 1.7x)")
    if t_ray is not None:
        console.print(f"Ray vs the pool (once started): {t_ray / t_pool:.2f} of the pool's time (goal <= 1.15)")
    if args.json:
        args.json.write_text(json.dumps({
            "n": n_in, "inline_s": t_in, "pool_s": t_pool, "ray_s": t_ray, "ray_start_s": t_ray_start, "workers": args.workers,
            "per_episode_inline_s": t_in / n_in, "speedup_pool": t_in / t_pool, "ray_over_pool": None if t_ray is None else t_ray / t_pool,
        }, indent=1) + "\n")
        console.print(f"results written to {args.json}")


if __name__ == "__main__":
    main()
