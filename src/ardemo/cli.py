"""The ``ardemo`` command: parse arguments, call one library function, print the result.

Nothing imports this module. Errors users can cause (``ArdemoError``) become one sentence on
stderr and exit code 1.
"""

from __future__ import annotations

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


def catalog_table(ds, title: str | None = None) -> Table:
    """A rich table of a dataset's catalog (one row per episode)."""
    table = Table(title=title or f"{ds.path}  ({len(ds)} episodes)")
    for col in ("episode", "task", "source", "operator", "samples", "duration s", "complete", "parent"):
        table.add_column(col, justify="right" if col in ("samples", "duration s") else "left")
    for row in ds.catalog():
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
def info(dataset: Path = typer.Argument(..., help="dataset folder")) -> None:
    """Print a dataset's catalog as a table; exit 1 if some episode file is damaged."""
    from .dataset import Dataset

    ds = Dataset.open(dataset)
    console.print(catalog_table(ds))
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
    with progress_bar() as bar:
        job = bar.add_task(f"process ({method})", total=len(src.ids()))
        results = process_dataset(src, dst, method, params, progress=lambda done, total: bar.update(job, completed=done))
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
    with progress_bar() as bar:
        job = bar.add_task(f"replay ({judge})", total=n)
        results = replay_dataset(ds, judge=judge, video_dir=video, task=task, progress=lambda k: bar.advance(job, k))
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
def _train_progress(bar: Progress):
    """(build_progress, train_progress, on_selected) callbacks driving two bars: replays, epochs."""
    jobs: dict[str, int] = {}

    def on_selected(n: int) -> None:
        jobs["replay"] = bar.add_task("replay demonstrations (learning data)", total=n)

    def build(k: int) -> None:
        bar.advance(jobs["replay"], k)

    def epoch(task: str, done: int, total: int, loss: float) -> None:
        if task not in jobs:
            jobs[task] = bar.add_task(f"train {task}", total=total)
        bar.update(jobs[task], completed=done, description=f"train {task}  loss {loss:.4f}")

    return build, epoch, on_selected


@app.command()
def train(
    dataset: Optional[Path] = typer.Argument(None, help="dataset folder (raw or processed demonstrations); not needed with --config"),
    out: Path = typer.Option(..., "--out", help="run folder to write (checkpoints, config.json, train_log.json)"),
    policy: str = typer.Option("bc", "--policy", help="bc (MLP on the current observation) or bc-chunk (predicts a chunk of future actions)"),
    epochs: int = typer.Option(100, "--epochs", help="passes over the training samples"),
    seed: int = typer.Option(0, "--seed", help="seeds weight init and shuffling (same seed, same weights)"),
    accepted_only: bool = typer.Option(False, "--accepted-only", help="only episodes reviewed as accepted (default: accepted and unreviewed; rejected never)"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes (default: one policy per task in the dataset)"),
    config: Optional[Path] = typer.Option(None, "--config", help="repeat the run a config.json describes (dataset, episodes, settings)"),
) -> None:
    """Train behaviour-cloning policies (one per task) on a dataset's demonstrations."""
    from .learn.policy import POLICIES, PolicyConfig
    from .learn.train import TrainConfig, train_from_config, train_run

    if config is None and dataset is None:
        raise typer.BadParameter("give a DATASET folder, or --config of a run to repeat.", param_hint="DATASET")
    if policy not in POLICIES:
        raise typer.BadParameter(f"choose {' or '.join(POLICIES)}.", param_hint="--policy")
    if task is not None:
        _check_task(task)
    with progress_bar() as bar:
        build, epoch, on_selected = _train_progress(bar)
        if config is not None:
            report = train_from_config(config, out, progress=epoch, build_progress=build)
        else:
            report = train_run(dataset, out, PolicyConfig.for_kind(policy), TrainConfig(epochs=epochs, seed=seed), accepted_only=accepted_only,
                               task=task, progress=epoch, build_progress=build, on_selected=on_selected)
    if report.selection_summary:
        console.print(report.selection_summary)
    for d in report.drops:
        console.print(f"dropped {d.id} ({d.task}): {d.reason}", markup=False, highlight=False)
    table = Table(title=f"trained {policy if config is None else 'as configured'} → {report.run}")
    for col in ("task", "demos", "samples", "epochs", "loss first → last", "train s"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for r in report.tasks:
        table.add_row(r.task, str(r.episodes), str(r.samples), str(r.epochs), f"{r.first_loss:.4f} → {r.final_loss:.4f}", f"{r.seconds:.1f}")
    console.print(table)
    console.print(f"learning data built by replay in {report.build_seconds:.1f} s; run written to {report.run} "
                  f"({', '.join(p.name for p in report.files)})")


@app.command(name="eval")
def eval_(
    run: Path = typer.Argument(..., help="run folder written by ardemo train"),
    task: str = typer.Option(..., "--task", help="reach3, push or pick_place (the run must have been trained on it)"),
    episodes: int = typer.Option(50, "--episodes", help="closed-loop episodes on fresh random scenes"),
    seed: int = typer.Option(0, "--seed", help="evaluation seed (scenes; training scenes are always avoided)"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="write the rows {run, task, episode, success, final_distance, steps} here"),
    save_rollouts: Optional[Path] = typer.Option(None, "--save-rollouts", help="dataset folder receiving every rollout as an episode (source = policy)"),
    video: Optional[Path] = typer.Option(None, "--video", help="folder for MP4s of the first rollouts"),
    videos: int = typer.Option(3, "--videos", help="how many rollouts --video renders"),
) -> None:
    """Evaluate a trained policy in closed loop in the gymnasium env of its task."""
    import json

    import numpy as np

    from .learn.evaluate import evaluate, success_rate

    _check_task(task)
    if episodes <= 0:
        raise typer.BadParameter("must be a positive number of episodes.", param_hint="--episodes")
    with progress_bar() as bar:
        job = bar.add_task(f"eval {task}", total=episodes)
        rows = evaluate(run, task, episodes=episodes, seed=seed, save_rollouts=save_rollouts, video_dir=video, videos=videos,
                        progress=lambda k: bar.advance(job, k))
    table = Table(title=f"closed-loop evaluation of {run} on {episodes} fresh {task} scenes")
    for col in ("task", "episodes", "success", "mean final distance mm", "mean steps"):
        table.add_column(col, justify="left" if col == "task" else "right")
    table.add_row(task, str(len(rows)), f"{success_rate(rows):.0%} ({sum(r.success for r in rows)})",
                  f"{1000 * np.mean([r.final_distance for r in rows]):.1f}", f"{np.mean([r.steps for r in rows]):.0f}")
    console.print(table)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        keys = ("run", "task", "episode", "success", "final_distance", "steps")
        json_out.write_text(json.dumps([{k: r.to_dict()[k] for k in keys} for r in rows], indent=1) + "\n")
        console.print(f"rows written to {json_out}")
    if save_rollouts is not None:
        console.print(f"rollouts written to {save_rollouts} (source = policy)")
    if video is not None:
        console.print(f"videos written to {video}")


# --- end of section ---


# --- export commands (issue 10: export) ---
# (add this section's commands below this line)

# --- end of section ---


# --- generation commands (issue 11: generate) ---
# (add this section's commands below this line)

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
