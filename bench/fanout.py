"""The same generate+validate job in this process, on 2 local worker processes and on Ray (2 CPUs).

    .venv/bin/python bench/fanout.py --n 200 --out /tmp/ardemo-fanout [--json results.json] [--sequential]

One synthetic human demonstration per task is the source; ``--n`` demonstrations are generated
in all (split over the three sources, interleaved), each validated in both judges and by DTW and
written into one fresh dataset per executor. Prints the wall times and the ratios against the
in-process run measured here, in this process: speed-up of 2 workers (goal >= 1.7x on 2 cores)
and Ray relative to the pool once Ray is started (goal: within 15 %). Ray's start is timed on its
own; the pool's and Ray's first items include their workers' start-up (imports, models).

By default the three executors run the job **interleaved**: all three are started, and the job is
cut into chunks of ``--chunk`` items that run in-process, then on the pool, then on Ray, chunk
after chunk (every executor makes exactly the same episodes: an item's scene is seeded by the
job seed, its source and its index). Whatever else the machine is doing then slows all three
alike, so the ratios hold on a busy machine; ``--sequential`` runs the three jobs one after the
other instead (for an idle machine). The per-episode cost (in-process s / episode) feeds
docs/scale.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.generate import generate_dataset
from ardemo.generate.job import GenerateJob, plan_items
from ardemo.run import make_executor

TASKS = ("reach3", "push", "pick_place")


def run(src: Dataset, out_dir: Path, n_per_source: int, ex) -> tuple[float, int, int]:
    """One whole job on ``ex``: wall seconds, episodes generated, valid ones."""
    shutil.rmtree(out_dir, ignore_errors=True)
    with Dataset.create(out_dir) as out:
        t = time.perf_counter()
        rep = generate_dataset(src, out, n_per_source, seed=0, executor=ex)
        wall = time.perf_counter() - t
        assert len(out) == len(rep.results), "every generated episode lands in the one dataset"
    return wall, len(rep.results), sum(r.valid for r in rep.results)


def run_interleaved(src: Dataset, root: Path, n_per_source: int, executors: dict, chunk: int, console: Console) -> dict[str, tuple[float, int, int]]:
    """The job cut into chunks, each chunk run on every executor in turn: per executor (wall
    seconds summed over its chunks, episodes generated, valid ones)."""
    ids = [r.id for r in src.catalog()]
    job_items = plan_items(ids, n_per_source)
    outs = {}
    for name in executors:
        shutil.rmtree(root / name, ignore_errors=True)
        outs[name] = Dataset.create(root / name)
    wall = dict.fromkeys(executors, 0.0)
    made = dict.fromkeys(executors, 0)
    valid = dict.fromkeys(executors, 0)
    job = GenerateJob(str(src.path), "", seed=0)
    for k in range(0, len(job_items), chunk):
        part = job_items[k : k + chunk]
        for name, ex in executors.items():
            fn = replace(job, out=str(outs[name].path))
            t = time.perf_counter()
            results = ex.map(fn, part)
            wall[name] += time.perf_counter() - t
            bad = [o.error for o in results if not o.ok]
            assert not bad, f"{name}: {bad[0]}"
            made[name] += len(results)
            valid[name] += sum(o.value.valid for o in results)
        console.print(f"{min(k + chunk, len(job_items))}/{len(job_items)}: " + ", ".join(f"{n} {wall[n]:.0f} s" for n in executors))
    for name, out in outs.items():
        assert len(out.ids()) == made[name], f"{name}: every generated episode lands in the one dataset"
        out.close()
    return {name: (wall[name], made[name], valid[name]) for name in executors}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="demonstrations to generate in all (a multiple of 3)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-fanout"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=12, help="items per interleaved chunk")
    ap.add_argument("--sequential", action="store_true", help="run the three jobs one after the other (an idle machine)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--skip-ray", action="store_true")
    args = ap.parse_args()
    console = Console()
    per_source = max(1, round(args.n / len(TASKS)))
    shutil.rmtree(args.out, ignore_errors=True)
    src = Dataset.create(args.out / "human")
    for task in TASKS:
        synthesize_dataset(src, task, 1, seed=0)
    load0 = os.getloadavg()[0]
    t_ray_start = None
    pool_name = f"{args.workers} local workers"
    with contextlib.ExitStack() as stack:
        executors = {"in this process": stack.enter_context(make_executor(workers=1)),
                     pool_name: stack.enter_context(make_executor(workers=args.workers))}
        if not args.skip_ray:
            t0 = time.perf_counter()
            executors["Ray"] = stack.enter_context(make_executor(workers=args.workers, ray="local"))
            t_ray_start = time.perf_counter() - t0
        if args.sequential:
            res = {}
            for name, ex in executors.items():
                res[name] = run(src, args.out / name.replace(" ", "-"), per_source, ex)
                console.print(f"{name}: {res[name][0]:.1f} s")
        else:
            res = run_interleaved(src, args.out, per_source, executors, args.chunk, console)
    load1 = os.getloadavg()[0]
    t_in, n_in, _ = res["in this process"]
    t_pool = res[pool_name][0]
    t_ray = res["Ray"][0] if "Ray" in res else None
    mode = "one after the other" if args.sequential else f"interleaved in chunks of {args.chunk}"
    table = Table(title=f"generate + validate {n_in} demonstrations (same job, same seeds; {mode}; load average {load0:.1f} -> {load1:.1f})")
    for c in ("where", "wall s", "episodes", "valid", "s / episode", "speed-up vs in-process"):
        table.add_column(c, justify="left" if c == "where" else "right")
    for name, (wall, n, v) in res.items():
        label = f"Ray, {args.workers} CPUs (started in {t_ray_start:.1f} s, not counted)" if name == "Ray" else name
        table.add_row(label, f"{wall:.1f}", str(n), f"{v / n:.0%}", f"{wall / n:.2f}", f"{t_in / wall:.2f}x")
    console.print(table)
    console.print(f"2 workers vs in-process: {t_in / t_pool:.2f}x (goal >= 1.7x)")
    if t_ray is not None:
        console.print(f"Ray vs the pool (once started): {t_ray / t_pool:.2f} of the pool's time (goal <= 1.15)")
    if args.json:
        args.json.write_text(json.dumps({
            "n": n_in, "mode": mode, "load_average": [load0, load1], "inline_s": t_in, "pool_s": t_pool, "ray_s": t_ray, "ray_start_s": t_ray_start,
            "workers": args.workers, "per_episode_inline_s": t_in / n_in, "speedup_pool": t_in / t_pool,
            "ray_over_pool": None if t_ray is None else t_ray / t_pool,
        }, indent=1) + "\n")
        console.print(f"results written to {args.json}")


if __name__ == "__main__":
    main()
