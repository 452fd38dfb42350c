"""BC on 1 human + 100 generated demonstrations vs BC on 25 human ones (issue 11, ARCADE's claim).

Per task, two training sets, both processed with the paper's method (Algorithm 1), as the
learning bench's headline rows:

* ``human25``: ``ardemo synth --n 25 --seed 100`` (25 synthetic AR demonstrations);
* ``gen101``: ``ardemo synth --n 1 --seed 0`` (the one source) + ``ardemo generate --n 100`` from it
  (only the valid ones: processing and training skip the rejected set).

Each set trains ``--policy`` with every ``--seeds`` seed and is evaluated closed loop on the same
``--episodes`` fresh scenes (``--eval-seed``; never a training scene). Prints success per task and
set (mean and min-max over seeds) and the ratio gen101 / human25 (goal: >= 1, i.e. at least the
success of 25 human demonstrations). Every stage is cached in ``--out`` (delete a folder to redo it).

    nice -n 5 .venv/bin/python bench/gen_vs_human.py --out /tmp/ardemo-gen-vs-human [--seeds 0 1 2] [--json results.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

ARDEMO = str(Path(sys.executable).with_name("ardemo"))
TASKS = ("reach3", "push", "pick_place")
SETS = ("human25", "gen101")


def sh(args: list[str], log: Path) -> None:
    """Run one ardemo command; its output goes to ``log``; a failure stops the bench with the log."""
    with log.open("a") as f:
        f.write("$ " + " ".join(args) + "\n")
        f.flush()
        proc = subprocess.run(args, stdout=f, stderr=subprocess.STDOUT, text=True)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(args[:2])} failed (exit {proc.returncode}); see {log}")


def build_sets(task: str, root: Path, n_human: int, n_gen: int, workers: int, log: Path, noise: float = 0.0) -> dict[str, Path]:
    """The two processed training sets of ``task`` (cached)."""
    out = {}
    h25 = root / task / "human25"
    if not (h25 / "processed").exists():
        sh([ARDEMO, "synth", "--task", task, "--n", str(n_human), "--seed", "100", "--out", str(h25 / "raw")], log)
        sh([ARDEMO, "process", str(h25 / "raw"), "--out", str(h25 / "processed"), "--workers", str(workers)], log)
    out["human25"] = h25 / "processed"
    g = root / task / "gen101"
    if not (g / "processed").exists():
        sh([ARDEMO, "synth", "--task", task, "--n", "1", "--seed", "0", "--out", str(g / "source")], log)
        # the training set holds the source itself and what was generated from it
        sh([ARDEMO, "synth", "--task", task, "--n", "1", "--seed", "0", "--out", str(g / "raw")], log)
        sh([ARDEMO, "generate", str(g / "source"), "--n", str(n_gen), "--seed", "7", "--noise", str(noise), "--out", str(g / "raw"), "--workers", str(workers)], log)
        sh([ARDEMO, "process", str(g / "raw"), "--out", str(g / "processed"), "--workers", str(workers)], log)
    out["gen101"] = g / "processed"
    return out


def train_eval(task: str, data: Path, run: Path, args: argparse.Namespace, seed: int, log: Path) -> dict:
    """Train one policy and evaluate it (cached): success rate, mean final distance, seconds."""
    res = run / "result.json"
    if res.exists():
        return json.loads(res.read_text())
    t0 = time.perf_counter()
    sh([ARDEMO, "train", str(data), "--out", str(run), "--policy", args.policy, "--task", task, "--epochs", str(args.epochs), "--seed", str(seed)], log)
    t1 = time.perf_counter()
    rows_file = run / "eval.json"
    sh([ARDEMO, "eval", str(run), "--task", task, "--episodes", str(args.episodes), "--seed", str(args.eval_seed), "--json", str(rows_file), "--workers", str(args.workers)], log)
    t2 = time.perf_counter()
    rows = json.loads(rows_file.read_text())
    log_json = json.loads((run / "train_log.json").read_text())
    out = {
        "success": sum(bool(r["success"]) for r in rows) / len(rows),
        "final_distance_mm": 1e3 * statistics.fmean(float(r["final_distance"]) for r in rows),
        "episodes": len(rows),
        "train_wall_s": t1 - t0,
        "eval_wall_s": t2 - t1,
        "train_cpu_s": _cpu_seconds(log_json),
    }
    res.write_text(json.dumps(out, indent=1))
    return out


def _cpu_seconds(train_log: list[dict]) -> float:
    """CPU seconds of the training loop (``train_log.json`` holds one report per task)."""
    return float(sum(r.get("cpu_seconds", 0.0) for r in train_log))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-gen-vs-human"))
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--policy", default="bc-chunk")
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--n-human", type=int, default=25)
    ap.add_argument("--n-gen", type=int, default=100)
    ap.add_argument("--noise", type=float, default=0.0, help="ardemo generate --noise (m of smooth noise on free-space segments)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    console = Console()
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "commands.log"
    results: dict = {}
    for task in args.tasks:
        with console.status(f"{task}: building the training sets"):
            sets = build_sets(task, args.out, args.n_human, args.n_gen, args.workers, log, args.noise)
        for name in SETS:
            for seed in args.seeds:
                with console.status(f"{task}/{name}: train + eval, seed {seed}"):
                    r = train_eval(task, sets[name], args.out / task / f"run-{name}-{args.policy}-s{seed}", args, seed, log)
                results.setdefault(task, {}).setdefault(name, []).append({"seed": seed, **r})
                console.print(f"{task:10s} {name:8s} seed {seed}: {r['success']:.0%} success, final distance {r['final_distance_mm']:.1f} mm")
    table = Table(title=f"{args.policy}: 1 human + {args.n_gen} generated vs {args.n_human} human ({args.episodes} fresh scenes, seeds {args.seeds})")
    for c in ("task", f"{args.n_human} human", f"1 + {args.n_gen} generated", "gen / human", "goal >= 1"):
        table.add_column(c, justify="left" if c == "task" else "right")
    summary = {}
    for task, by_set in results.items():
        means = {}
        cells = []
        for name in SETS:
            s = [r["success"] for r in by_set[name]]
            means[name] = statistics.fmean(s)
            cells.append(f"{means[name]:.0%} ({min(s):.0%}-{max(s):.0%})")
        ratio = means["gen101"] / means["human25"] if means["human25"] > 0 else float("inf")
        summary[task] = {"human25": means["human25"], "gen101": means["gen101"], "ratio": ratio}
        table.add_row(task, *cells, f"{ratio:.2f}x", "met" if means["gen101"] >= means["human25"] else "NOT met")
    console.print(table)
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "results": results, "summary": summary}, indent=1))
        console.print(f"results -> {args.json}")


if __name__ == "__main__":
    main()
