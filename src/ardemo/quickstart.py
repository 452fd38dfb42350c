"""The embedded default job behind ``ardemo quickstart``.

synthesize (the synthetic AR demonstrator, through the live CaptureSession) -> record -> process
(Algorithm 1 key points + key-preserving downsampling) -> replay raw and processed episodes in our
joint-driven MuJoCo Fetch and in the stock gymnasium-robotics envs -> the trajectory figure and
one video per task -> a short BC run (bc-gmm, :data:`QUICK_POLICY`) on the processed demonstrations and
its closed-loop success. Every file written is named in the report.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.progress import Progress
from rich.table import Table

from .demonstrator import synthesize_dataset
from .dataset import Dataset
from .errors import DatasetError
from .processing import process_dataset
from .sim import replay_dataset, summarize
from .tasks import TASK_NAMES
from .viz import plot_dataset

QUICK_DEMOS = 10
"""Demonstrations per task the quickstart synthesizes (``--n``): enough for its bc-gmm run to
learn reach3 (10 demonstrations: ~90 %), few enough for about 3 minutes in all."""


@dataclass
class QuickstartReport:
    """What quickstart produced: tables to print and lines naming the files it wrote."""

    tables: list[Table] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    replay: list[dict] = field(default_factory=list)
    """Per (episodes, task, judge): success rate and mean final distance."""
    bc: list[dict] = field(default_factory=list)
    """Per task: demonstrations trained on and closed-loop success of the quickstart's BC run."""


def recording_table(ds: Dataset) -> Table:
    """Per task: episodes, mean duration, samples, tracked fraction, reachable fraction, IK error."""
    table = Table(title=f"recorded demonstrations  ({ds.path})")
    for col in ("task", "episodes", "mean s", "samples", "tracked %", "reachable %", "IK err p95 mm"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for task in TASK_NAMES:
        ids = ds.ids(task=task)
        if not ids:
            continue
        eps = [ds.load(i) for i in ids]
        tracked = np.concatenate([e.tracked for e in eps])
        err = np.concatenate([e.ik_error for e in eps])
        table.add_row(
            task,
            str(len(eps)),
            f"{np.mean([e.duration for e in eps]):.1f}",
            str(sum(len(e) for e in eps)),
            f"{100 * tracked.mean():.1f}",
            f"{100 * np.mean(err <= 0.002):.1f}",
            f"{1000 * np.percentile(err, 95):.2f}",
        )
    return table


def processing_table(results) -> Table:
    """Per task: samples raw -> processed, key points, key-event recall, smoothness, deviation."""
    table = Table(title="processing (paper: Algorithm 1 key points + every K-th sample)")
    for col in ("task", "samples raw → kept", "keys", "recall grasp/release", "recall arrival", "LDLJ raw → kept", "mean dev mm"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for task in TASK_NAMES:
        rs = [r for r in results if r.task == task]
        if not rs:
            continue
        m = [r.metrics for r in rs]

        def mean(key: str) -> float:
            vals = [x[key] for x in m if x.get(key) is not None and np.isfinite(x[key])]
            return float(np.mean(vals)) if vals else float("nan")

        gr = [mean("recall_grasp"), mean("recall_release")]
        table.add_row(
            task,
            f"{np.mean([r.n_raw for r in rs]):.0f} → {np.mean([r.n_processed for r in rs]):.0f}",
            f"{np.mean([r.n_keys for r in rs]):.0f}",
            "-" if all(np.isnan(gr)) else "/".join(f"{v:.2f}" for v in gr),
            f"{mean('recall_arrival'):.2f}",
            f"{mean('ldlj_raw'):.1f} → {mean('ldlj'):.1f}",
            f"{1000 * mean('dev_path_mean_m'):.1f}",
        )
    return table


def replay_table(rows: list[dict]) -> Table:
    """Success of raw and processed demonstrations in both judges."""
    table = Table(title="replay as delta joints (ardemo = our MuJoCo Fetch, gymnasium = stock Fetch*-v4)")
    for col in ("episodes", "task", "judge", "success", "mean final distance mm"):
        table.add_column(col, justify="left" if col in ("episodes", "task", "judge") else "right")
    for r in rows:
        table.add_row(r["episodes_kind"], r["task"], r["judge"], f"{r['success_rate']:.0%} ({r['successes']}/{r['episodes']})", f"{1000 * r['mean_final_distance']:.1f}")
    return table


def _fresh_dataset(path: Path, name: str) -> Dataset:
    if path.exists():
        Dataset.open(path)  # refuse to delete anything that is not one of our datasets
        shutil.rmtree(path)
    return Dataset.create(path, name=name)


def run_quickstart(out: Path, n: int = QUICK_DEMOS, seed: int = 0, bar: Progress | None = None, videos: bool = True, learn: bool = True) -> QuickstartReport:
    """Run the whole embedded default into ``out`` (its ``raw``/``processed`` datasets are remade);
    ``learn``: end with a short BC run on the processed demonstrations (needs the learn extra)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out} exists and is not a folder.")
    out.mkdir(parents=True, exist_ok=True)
    raw = _fresh_dataset(out / "raw", "quickstart-raw")
    processed = _fresh_dataset(out / "processed", "quickstart-processed")
    report = QuickstartReport()

    def step(label: str, total: int):
        if bar is None:
            return lambda k=1: None
        job = bar.add_task(label, total=total)
        return lambda k=1: bar.advance(job, k)

    advance = step("synthesize + record", n * len(TASK_NAMES))
    for task in TASK_NAMES:
        synthesize_dataset(raw, task, n, seed=seed, progress=advance)
    report.tables.append(recording_table(raw))
    report.lines.append(f"raw demonstrations:       {raw.path}")

    advance = step("process (key poses)", len(raw))
    results = process_dataset(raw, processed, method="paper", progress=lambda done, total: advance(1))
    report.tables.append(processing_table(results))
    report.lines.append(f"processed demonstrations: {processed.path}")

    rows = []
    for kind, ds in (("raw", raw), ("processed", processed)):
        advance = step(f"replay {kind} (both judges)", len(ds))
        for row in summarize(replay_dataset(ds, judge="both", progress=advance)):
            rows.append({"episodes_kind": kind, **row})
    report.replay = rows
    report.tables.append(replay_table(rows))

    fig = plot_dataset(processed, out / "demonstrations.png", raw=raw)
    report.lines.append(f"figure (raw with key points above processed): {fig}")
    if videos:
        from .sim.video import render_episode_video

        advance = step("render videos", len(TASK_NAMES))
        video_dir = out / "videos"
        for task in TASK_NAMES:
            ids = processed.ids(task=task)
            if ids:
                path = render_episode_video(processed.load(ids[0]), video_dir / f"{task}.mp4")
                report.lines.append(f"video ({task}, processed): {path}")
            advance(1)
    if learn:
        _quick_bc(processed, out / "bc-run", report, step, seed=seed)
    return report


QUICK_BC_EPISODES = 10
"""Closed-loop evaluation episodes per task of the quickstart's BC run."""
QUICK_POLICY = "bc-gmm"
"""The quickstart's policy: bc-gmm (grip-point targets, relative inputs) is the one that learns
from a few demonstrations (docs/learning.md: reach3 ~90 % from 10)."""


def _quick_bc(processed: Dataset, run: Path, report: QuickstartReport, step, seed: int = 0) -> None:
    """A short BC run on the processed demonstrations: :data:`QUICK_POLICY` per task, then its success on
    fresh scenes (skipped with a note when torch, the learn extra, is missing)."""
    from .learn import MissingExtraError
    from .learn.evaluate import evaluate, success_rate
    from .learn.policy import PolicyConfig
    from .learn.train import TrainConfig, train_run

    try:
        advance = step("BC: replay processed demos for learning data", len(processed))
        jobs: dict[str, object] = {}

        def epoch(task: str, done: int, total: int, loss: float) -> None:
            if task not in jobs:
                jobs[task] = step(f"BC: train {task}", total)
            jobs[task]()

        pol = PolicyConfig.for_kind(QUICK_POLICY)
        result = train_run(processed.path, run, pol, TrainConfig.for_policy(pol, seed=seed),  # the policy's defaults (D4 images)
                           progress=epoch, build_progress=advance)
    except MissingExtraError as exc:
        report.lines.append(f"skipped the BC run: {exc}")
        return
    table = Table(title=f"BC ({QUICK_POLICY}) trained on the processed demonstrations, closed loop on {QUICK_BC_EPISODES} fresh scenes per task")
    for col in ("task", "demos", "train s", "success", "mean final distance mm"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for r in result.tasks:
        advance = step(f"BC: evaluate {r.task}", QUICK_BC_EPISODES)
        rows = evaluate(run, r.task, episodes=QUICK_BC_EPISODES, seed=seed, progress=advance)
        report.bc.append({"task": r.task, "demos": r.episodes, "success_rate": success_rate(rows)})
        table.add_row(r.task, str(r.episodes), f"{r.seconds:.0f}", f"{success_rate(rows):.0%} ({sum(x.success for x in rows)}/{len(rows)})",
                      f"{1000 * np.mean([x.final_distance for x in rows]):.0f}")
    report.tables.append(table)
    report.lines.append(f"BC run (policies, config.json): {run}  (a few demonstrations only; see docs/learning.md for 25)")
