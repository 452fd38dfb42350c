"""The ``ardemo`` command: parse arguments, call one library function, print the result.

Nothing imports this module. Errors users can cause (``ArdemoError``) become one sentence on
stderr and exit code 1.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True, help="ardemo: teach a robot arm with your own hands in AR.")
console = Console()
err_console = Console(stderr=True)


# --- foundation commands (synth, info, quickstart) ---


def progress_bar() -> Progress:
    """The progress bar every long command shows (on stderr-free stdout console)."""
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(), console=console
    )


def _check_task(task: str) -> str:
    from .tasks import TASK_NAMES

    if task not in TASK_NAMES:
        raise typer.BadParameter(f"unknown task {task!r}; choose one of {', '.join(TASK_NAMES)}.", param_hint="--task")
    return task


def catalog_table(ds, title: str | None = None, limit: int | None = None) -> Table:
    """A rich table of a dataset's catalog (one row per episode; the first ``limit`` ones)."""
    total = len(ds)
    table = Table(title=title or f"{ds.path}  ({total} episodes)")
    if limit is not None and total > limit:
        table.caption = f"the first {limit} of {total} episodes (--limit 0 shows all)"
    for col in ("episode", "task", "source", "operator", "samples", "duration s", "complete", "parent"):
        table.add_column(col, justify="right" if col in ("samples", "duration s") else "left")
    for row in ds.catalog(limit=limit):
        table.add_row(row.id, row.task, row.source, row.operator, str(row.n_samples), f"{row.duration_s:.2f}", "yes" if row.complete else "[red]no[/]", row.parent or "")
    return table


@app.command()
def synth(
    task: str = typer.Option(..., "--task", help="reach3, push or pick_place"),
    n: int = typer.Option(10, "--n", help="number of demonstrations"),
    out: Path = typer.Option(..., "--out", help="dataset folder (created, or appended to)"),
    seed: int = typer.Option(0, "--seed", help="run seed; episode seeds derive from it"),
    no_noise: bool = typer.Option(False, "--no-noise", help="turn every tracking/tremor/calibration noise term off"),
) -> None:
    """Synthesize demonstrations with the synthetic AR demonstrator, recorded through the live pipeline."""
    from .capture.synthetic import synthesize_dataset
    from .dataset import Dataset
    from .demonstrator import DemonstratorConfig

    _check_task(task)
    if n <= 0:
        raise typer.BadParameter("must be a positive number of demonstrations.", param_hint="--n")
    ds = Dataset.open_or_create(out)
    start = len(ds.ids(task=task))
    config = DemonstratorConfig(noise=not no_noise) if no_noise else DemonstratorConfig()
    with progress_bar() as bar:
        job = bar.add_task(f"synth {task}", total=n)
        ids = synthesize_dataset(ds, task, n, seed=seed, config=config, start_index=start, progress=lambda k: bar.advance(job, k))
    console.print(f"recorded {len(ids)} {task} episodes into {ds.path}")


@app.command()
def info(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    limit: int = typer.Option(50, "--limit", help="episodes listed one per row (0 = all); the summary always covers all"),
    check: bool = typer.Option(False, "--check", help="check every episode file, even in a large folder unchanged since its last check"),
) -> None:
    """Print a dataset's catalog as a table and a summary (human vs generated, verdicts, validation); exit 1 if some episode file is damaged."""
    from .dataset import Dataset

    ds = Dataset.open(dataset, full_check=check)
    console.print(catalog_table(ds, limit=limit or None))
    console.print(summary_table(ds))
    for problem in ds.problems:
        err_console.print(f"error: {problem}", markup=False, highlight=False)
    if ds.problems:
        raise typer.Exit(1)


@app.command()
def quickstart(
    out: Path = typer.Option(Path("quickstart-out"), "--out", help="output folder"),
    n: int = typer.Option(3, "--n", help="demonstrations per task"),
    seed: int = typer.Option(0, "--seed"),
    no_video: bool = typer.Option(False, "--no-video", help="skip rendering the videos"),
) -> None:
    """The embedded default: synthesize, record, process, replay in both judges, plot, render videos."""
    from .quickstart import run_quickstart

    if n <= 0:
        raise typer.BadParameter("must be a positive number of demonstrations.", param_hint="--n")
    with progress_bar() as bar:
        report = run_quickstart(out, n=n, seed=seed, bar=bar, videos=not no_video)
    for table in report.tables:
        console.print(table)
    for line in report.lines:
        console.print(line)

# --- processing commands (process, plot, metrics) ---


def _fmt(v, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def metrics_table(rows: list[dict], title: str) -> Table:
    """A rich table of aggregated processing metrics, one row per (task, method); samples and keys
    are totals over the episodes, deviations are the processed path's from the true path."""
    table = Table(title=title)
    cols = ("task", "method", "episodes", "samples raw→out", "keys", "recall grasp", "recall release",
            "recall arrival", "precision", "LDLJ raw→out", "SPARC raw→out", "dev mean/max mm", "compression")
    for c in cols:
        table.add_column(c, justify="left" if c in ("task", "method") else "right")
    for r in rows:
        table.add_row(
            str(r.get("task")), str(r.get("method")), str(r.get("n_episodes")),
            f"{_fmt(r.get('n_raw'), '.0f')}→{_fmt(r.get('n_processed'), '.0f')}",
            _fmt(r.get("n_keys"), "d") if isinstance(r.get("n_keys"), int) else "-",
            _fmt(r.get("recall_grasp")), _fmt(r.get("recall_release")), _fmt(r.get("recall_arrival")), _fmt(r.get("precision")),
            f"{_fmt(r.get('ldlj_raw'), '.1f')}→{_fmt(r.get('ldlj'), '.1f')}",
            f"{_fmt(r.get('sparc_raw'), '.2f')}→{_fmt(r.get('sparc'), '.2f')}",
            "-" if r.get("dev_path_mean_m") is None else f"{1000 * r['dev_path_mean_m']:.1f}/{1000 * r['dev_path_max_m']:.1f}",
            _fmt(r.get("compression"), ".1f"),
        )
    return table


@app.command()
def process(
    dataset: Path = typer.Argument(..., help="source dataset folder"),
    out: Path = typer.Option(..., "--out", help="output dataset folder (created, or appended to)"),
    method: str = typer.Option("paper", "--method", help="paper, every-k, rdp, awe, one-euro, savgol; chain with +, e.g. savgol+paper"),
    window: Optional[int] = typer.Option(None, "--window", help="paper: window length W, samples"),
    sharp_turn: Optional[float] = typer.Option(None, "--sharp-turn", help="paper: sharp-turn threshold, degrees"),
    dense: Optional[float] = typer.Option(None, "--dense", help="paper: dense-region threshold, 1/m (inverse mean pairwise distance)"),
    keep_every: Optional[int] = typer.Option(None, "--keep-every", help="paper, every-k: keep every K-th sample"),
    epsilon: Optional[float] = typer.Option(None, "--epsilon", help="rdp: tolerance, metres"),
    error_bound: Optional[float] = typer.Option(None, "--error-bound", help="awe: reconstruction error bound, metres"),
    workers: Optional[int] = typer.Option(None, "--workers", help="worker processes (default: one per core; 1 = in this process)"),
    ray: Optional[str] = typer.Option(None, "--ray", help="fan out on Ray: local, or a cluster address host:port"),
) -> None:
    """Process every episode (key poses + downsampling, a baseline, or a smoother); metrics go to the output catalog."""
    from .dataset import Dataset
    from .processing import make_method, process_dataset, summarize

    if out.resolve() == dataset.resolve():
        raise typer.BadParameter("must differ from the source dataset.", param_hint="--out")
    params = dict(window=window, sharp_turn=sharp_turn, dense=dense, keep_every=keep_every, epsilon=epsilon, error_bound=error_bound)
    make_method(method, params)  # reject a bad method or parameter before creating --out
    src = Dataset.open(dataset)
    dst = Dataset.open_or_create(out, robot=src.robot)
    n = len(src.ids())
    failures: list = []
    with fanout(workers, ray, n) as ex, progress_bar() as bar:
        job = bar.add_task(f"process ({method}) {ex.describe()}", total=n)
        results = process_dataset(src, dst, method, params, progress=lambda done, total: bar.update(job, completed=done), executor=ex, failures=failures)
    print_failures("could not be processed", [(f.source_id, f.error) for f in failures])
    console.print(metrics_table(summarize([r.metrics for r in results]), f"{len(results)} episodes → {dst.path}"))


@app.command()
def plot(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    out: Path = typer.Option(..., "--out", help="PNG file to write"),
    episode: Optional[list[str]] = typer.Option(None, "--episode", help="episode id (repeatable); default: the first raw episode of each task"),
    method: str = typer.Option("paper", "--method", help="method for raw episodes (processed in memory)"),
    raw: Optional[Path] = typer.Option(None, "--raw", help="raw dataset holding the parents of DATASET's processed episodes"),
) -> None:
    """Draw raw demonstrations with their key points above the processed ones (the paper's Figure 3)."""
    from .dataset import Dataset
    from .viz import plot_dataset

    raw_ds = None if raw is None else Dataset.open(raw)
    path = plot_dataset(Dataset.open(dataset), out, episode_ids=episode or None, method=method, raw=raw_ds)
    console.print(f"figure written to {path}")


@app.command()
def metrics(dataset: Path = typer.Argument(..., help="dataset folder (processed: its catalog holds the metrics)")) -> None:
    """Table of the processing metrics in a dataset's catalog, per task and method."""
    from .dataset import Dataset
    from .processing import dataset_summary

    ds = Dataset.open(dataset)
    rows = dataset_summary(ds)
    if not rows:
        console.print(f"{ds.path} has no processing metrics; run `ardemo process` to make some.")
        return
    console.print(metrics_table(rows, f"processing metrics in {ds.path}"))


# --- sim commands (replay) ---


@app.command()
def replay(
    dataset: Path = typer.Argument(..., help="dataset folder (raw or processed episodes)"),
    judge: str = typer.Option("both", "--judge", help="ardemo (our joint-driven MuJoCo Fetch), gymnasium (the stock Fetch*-v4 envs) or both"),
    video: Optional[Path] = typer.Option(None, "--video", help="folder for one MP4 per episode"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="write the per-episode results (a JSON list) here"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes"),
    workers: Optional[int] = typer.Option(None, "--workers", help="worker processes (default: one per core; 1 = in this process)"),
    ray: Optional[str] = typer.Option(None, "--ray", help="fan out on Ray: local, or a cluster address host:port"),
) -> None:
    """Replay episodes as delta joints in simulation and judge them (ours and/or the stock envs)."""
    import json

    from .dataset import Dataset
    from .sim import JUDGES, replay_dataset, summarize

    if judge not in (*JUDGES, "both"):
        raise typer.BadParameter("choose ardemo, gymnasium or both.", param_hint="--judge")
    if task is not None:
        _check_task(task)
    ds = Dataset.open(dataset)
    n = len(ds.ids(task=task))
    failures: list = []
    with fanout(workers, ray, n) as ex, progress_bar() as bar:
        job = bar.add_task(f"replay ({judge}) {ex.describe()}", total=n)
        results = replay_dataset(ds, judge=judge, video_dir=video, task=task, progress=lambda k: bar.advance(job, k), executor=ex, failures=failures)
    print_failures("could not be replayed", [(f.episode, f.error) for f in failures])
    table = Table(title=f"replay of {n} episodes in {ds.path}")
    for col in ("task", "judge", "episodes", "success rate", "mean final distance m"):
        table.add_column(col, justify="left" if col in ("task", "judge") else "right")
    for row in summarize(results):
        table.add_row(row["task"], row["judge"], str(row["episodes"]), f"{row['success_rate']:.0%} ({row['successes']})", f"{row['mean_final_distance']:.4f}")
    console.print(table)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps([r.to_dict() for r in results], indent=1) + "\n")
        console.print(f"results written to {json_out}")
    if video is not None:
        console.print(f"videos written to {video}")

# --- server commands (serve) ---


@app.command()
def serve(
    dataset: Path = typer.Option(..., "--dataset", help="dataset folder the takes are recorded into (created if missing)"),
    task: str = typer.Option(..., "--task", help="task of every take: reach3, push or pick_place"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to bind; a non-loopback one serves HTTPS/WSS with a pairing token"),
    port: int = typer.Option(8443, "--port", help="HTTP(S) port (0 = any free port)"),
    ros_tcp_port: int = typer.Option(10000, "--ros-tcp-port", help="ROS-TCP endpoint port (0 = any free port, -1 = none)"),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="headset->robot calibration JSON (default: the documented default alignment)"),
    operator: str = typer.Option("", "--operator", help="operator name recorded with each take"),
    ros_allow: list[str] = typer.Option([], "--ros-allow", help="ROS-TCP client address or network allowed beyond loopback (repeat, or comma-separate)"),
    scene_seed: int = typer.Option(0, "--scene-seed", help="seed of the task scene (block, goal, waypoints) shown in the headset"),
    ik_processes: int = typer.Option(0, "--ik-processes", help="run the headsets' IK in this many worker processes (for many headsets on a many-core host; 0 = in the server process)"),
) -> None:
    """Live AR capture: the headset page, the operator console and the ROS-TCP endpoint, one process (Ctrl-C stops)."""
    import numpy as np

    from .server.config import ServeConfig
    from .server.runner import describe, qr_text
    from .server.runner import serve as run_server
    from .tasks import get_task

    scene = get_task(_check_task(task)).sample_scene(np.random.default_rng(scene_seed))
    allow = tuple(a.strip() for item in ros_allow for a in item.split(",") if a.strip())
    config = ServeConfig(
        dataset=dataset, task=task, host=host, port=port, ros_tcp_port=None if ros_tcp_port < 0 else ros_tcp_port,
        ros_allow=allow, calibration=calibration, operator=operator, scene=scene, ik_processes=max(0, ik_processes),
    )

    def ready(info) -> None:
        console.print(qr_text(info.headset_url), markup=False, highlight=False)
        for line in describe(info):
            console.print(line, markup=False, highlight=False, style="yellow" if line.startswith("warning") else None)
        console.print("serving; Ctrl-C stops (open takes are saved, marked incomplete)", style="bold")

    summary = run_server(config, on_ready=ready)
    from .dataset import Dataset

    ds = Dataset.open(dataset)
    table = Table(title=f"takes recorded this run ({len(summary.takes)})")
    for col in ("episode", "source", "samples", "duration s", "complete"):
        table.add_column(col, justify="right" if col in ("samples", "duration s") else "left")
    rows = {r.id: r for r in ds.catalog()}
    for eid in summary.takes:
        r = rows.get(eid)
        if r is not None:
            table.add_row(r.id, r.source, str(r.n_samples), f"{r.duration_s:.2f}", "yes" if r.complete else "[red]no[/]")
    console.print(table)


# --- robot commands (issue 9: check, replay, sim-fetch) ---
# (add this section's commands below this line)

# --- end of section ---


# --- review commands (issue 12: review, view) ---
# (add this section's commands below this line)

# --- end of section ---


# --- learning commands (issue 10: train, eval) ---
# (add this section's commands below this line)

# --- end of section ---


# --- export commands (issue 10: export) ---
# (add this section's commands below this line)

# --- end of section ---


# --- generation commands (issue 11: generate) ---
# (add this section's commands below this line)

WORKERS_HELP = "worker processes on this machine (default: one per core; 1 = in this process); with --ray local: Ray's CPUs"
RAY_HELP = "fan out on Ray: 'local' starts one on this machine (loopback), or the address host:port of a running cluster"


@contextmanager
def fanout(workers: Optional[int], ray: Optional[str], n_items: int):
    """The executor of ``--workers``/``--ray`` for a job of ``n_items`` (a job of one item runs
    in this process unless asked otherwise); its errors become one sentence and exit 1. SIGTERM
    cancels the job like Ctrl-C (the workers are stopped; what finished is kept)."""
    from .run import RunError, make_executor

    import signal

    if ray is None and workers is None and n_items <= 1:
        workers = 1
    try:
        ex = make_executor(workers=workers, ray=ray)
    except RunError as e:
        err_console.print(f"error: {e}", markup=False, highlight=False)
        raise typer.Exit(1)

    def on_term(signum, frame):  # a scheduler's SIGTERM stops the job as Ctrl-C does
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, on_term)
    try:
        yield ex
    finally:
        ex.close()
        signal.signal(signal.SIGTERM, before)


def summary_table(ds) -> Table:
    """Per task and source: episodes, verdicts and, for generated ones, the validation rates."""
    table = Table(title="summary (human vs generated)")
    table.caption = "valid: generated ones passing ardemo's judge, the gymnasium judge, DTW, and all three"
    cols = ("task", "source", "n", "done", "acc", "rej", "unrev", "ardemo", "gym", "DTW", "valid")
    for c in cols:
        table.add_column(c, justify="left" if c in ("task", "source") else "right")
    for r in ds.summary():
        v = r["validated"]
        rate = (lambda k: f"{r[k] / v:.0%}" if v else "-")
        table.add_row(
            r["task"], r["source"], str(r["episodes"]), str(r["complete"]), str(r["accepted"]), str(r["rejected"]), str(r["unreviewed"]),
            rate("ardemo_ok"), rate("gymnasium_ok"), rate("dtw_ok"), rate("valid"),
        )
    return table


def print_failures(what: str, failures: list[tuple[str, str]], limit: int = 10) -> None:
    """One line per item of a job that failed (the job itself went on)."""
    for eid, error in failures[:limit]:
        err_console.print(f"warning: {eid} {what}: {error}", markup=False, highlight=False)
    if len(failures) > limit:
        err_console.print(f"warning: {len(failures) - limit} more episodes {what}", markup=False, highlight=False)


@app.command()
def generate(
    source: Path = typer.Argument(..., help="dataset holding the human source demonstrations"),
    n: int = typer.Option(..., "--n", help="demonstrations to generate per source episode"),
    out: Path = typer.Option(..., "--out", help="output dataset folder (created, or appended to)"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's source episodes"),
    episodes: Optional[list[str]] = typer.Option(None, "--episodes", help="source episode id (repeatable); default: every usable human episode"),
    seed: int = typer.Option(0, "--seed", help="seed of the new scenes (and of the noise)"),
    noise: float = typer.Option(0.0, "--noise", help="extra smooth noise on free-space segments, m"),
    max_dtw: float = typer.Option(0.02, "--max-dtw", help="largest DTW RMS distance (m) to the aligned source path of a valid demonstration"),
    accepted_only: bool = typer.Option(False, "--accepted-only", help="use only accepted source episodes (default: accepted and unreviewed)"),
    figure: Optional[Path] = typer.Option(None, "--figure", help="PNG of the sources with (up to 12 per task of) their generated paths"),
    workers: Optional[int] = typer.Option(None, "--workers", help=WORKERS_HELP),
    ray: Optional[str] = typer.Option(None, "--ray", help=RAY_HELP),
) -> None:
    """Generate demonstrations from few: move each source into new scenes, re-solve IK, validate (both judges + DTW)."""
    from .dataset import Dataset
    from .generate import generate_dataset

    if task is not None:
        _check_task(task)
    if n <= 0:
        raise typer.BadParameter("must be a positive number of demonstrations per source.", param_hint="--n")
    if out.resolve() == source.resolve():
        raise typer.BadParameter("must differ from the source dataset.", param_hint="--out")
    src = Dataset.open(source)
    dst = Dataset.open_or_create(out, robot=src.robot)
    n_src = len(episodes) if episodes else len([r for r in src.catalog(task) if r.source != "generated"])
    with fanout(workers, ray, n * max(1, n_src)) as ex, progress_bar() as bar:
        job = bar.add_task(f"generate {ex.describe()}", total=None)
        report = generate_dataset(
            src, dst, n, task=task, episodes=episodes, seed=seed, noise=noise, accepted_only=accepted_only, max_dtw=max_dtw, executor=ex,
            progress=lambda done, total: bar.update(job, completed=done, total=total),
        )
    if report.skipped:
        console.print(f"sources: {report.skipped}")
    print_failures("could not be generated", [(f"{item.source_id} #{item.index}", error) for item, error in report.failures])
    table = Table(title=f"{len(report.results)} generated from {len(report.sources)} source episodes → {dst.path}")
    for col in ("task", "made", "ardemo", "gymnasium", "DTW", "valid", "rejected", "DTW mm"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for r in report.summary_rows():
        g = r["generated"]
        table.add_row(
            r["task"], str(g), f"{r['ardemo'] / g:.0%}", f"{r['gymnasium'] / g:.0%}", f"{r['dtw'] / g:.0%}",
            f"{r['valid'] / g:.0%} ({r['valid']})", str(g - r["valid"]), f"{1000 * r['dtw_rms_median']:.1f}",
        )
    console.print(table)
    console.print(f"episodes written to {dst.path} (rejected ones carry verdict 'rejected' and the reason)")
    if figure is not None:
        from .viz import plot_generated

        console.print(f"figure written to {plot_generated(src, dst, figure)}")

# --- end of section ---


def main() -> None:
    """Console-script entry point: run the Typer app, turning ArdemoError into one sentence."""
    from .errors import ArdemoError

    try:
        app()
    except ArdemoError as exc:
        err_console.print(f"error: {exc}", markup=False, highlight=False)
        raise SystemExit(1)
    except KeyboardInterrupt:
        raise SystemExit(130)
