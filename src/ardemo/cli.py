"""The ``ardemo`` command: parse arguments, call one library function, print the result.

Nothing imports this module. Errors users can cause (``ArdemoError``) become one sentence on
stderr and exit code 1.
"""

from __future__ import annotations

from contextlib import ExitStack, contextmanager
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


def catalog_table(ds, title: str | None = None, verdict: str | None = None, limit: int | None = None) -> Table:
    """A rich table of a dataset's catalog (one row per episode; only those with ``verdict``
    "accepted", "rejected" or "unreviewed" when given; the first ``limit`` ones)."""
    total = len(ds)
    table = Table(title=title or f"{ds.path}  ({total} episodes)")
    rows = ds.catalog(verdict=verdict, limit=limit)
    if limit is not None and len(rows) == limit:
        table.caption = f"the first {limit} {'' if verdict is None else verdict + ' '}episodes of {total} (--limit 0 shows all)"
    for col in ("episode", "task", "source", "operator", "samples", "duration s", "complete", "parent", "verdict"):
        table.add_column(col, justify="right" if col in ("samples", "duration s") else "left")
    for row in rows:
        table.add_row(row.id, row.task, row.source, row.operator, str(row.n_samples), f"{row.duration_s:.2f}", "yes" if row.complete else "[red]no[/]", row.parent or "", verdict_text(row.verdict))
    return table


def verdict_text(verdict: str | None) -> str:
    """A verdict for a rich table: green accepted, red rejected, dim unreviewed."""
    return {"accepted": "[green]accepted[/]", "rejected": "[red]rejected[/]"}.get(verdict or "", "[dim]unreviewed[/]")


@app.command()
def synth(
    task: str = typer.Option(..., "--task", help="reach3, push or pick_place"),
    n: int = typer.Option(10, "--n", help="number of demonstrations"),
    out: Path = typer.Option(..., "--out", help="dataset folder (created, or appended to)"),
    seed: int = typer.Option(0, "--seed", help="run seed; episode seeds derive from it"),
    no_noise: bool = typer.Option(False, "--no-noise", help="turn every tracking/tremor/calibration noise term off"),
    push_style: Optional[str] = typer.Option(None, "--push-style", help="push only: faces (default: one or two face-on legs) or line (one leg along the block->goal line)"),
    re_aim: bool = typer.Option(False, "--re-aim", help="push only: watch the block (sim replay) after every leg and re-aim, as a person does (docs/learning.md)"),
    perturb: float = typer.Option(0.0, "--perturb", help="with --re-aim: fraction of demonstrations whose first leg is deliberately imprecise (DART-style)"),
) -> None:
    """Synthesize demonstrations with the synthetic AR demonstrator, recorded through the live pipeline."""
    from .demonstrator import synthesize_dataset
    from .dataset import Dataset
    from .demonstrator import DemonstratorConfig
    from .tasks import PUSH_STYLES, PushTask

    _check_task(task)
    if push_style is not None and task != "push":
        raise typer.BadParameter(f"applies to the push task only, not {task}.", param_hint="--push-style")
    if push_style is not None and push_style not in PUSH_STYLES:
        raise typer.BadParameter(f"unknown push style {push_style!r}; choose one of {', '.join(PUSH_STYLES)}.", param_hint="--push-style")
    demonstrator_task = PushTask(push_style=push_style) if push_style else task
    if re_aim and (task != "push" or push_style == "line"):
        raise typer.BadParameter("re-aiming applies to the push task with face-on legs only.", param_hint="--re-aim")
    if perturb and not re_aim:
        raise typer.BadParameter("needs --re-aim (the open-loop demonstrator would not correct it).", param_hint="--perturb")
    if not 0.0 <= perturb <= 1.0:
        raise typer.BadParameter("must be a fraction between 0 and 1.", param_hint="--perturb")
    if n <= 0:
        raise typer.BadParameter("must be a positive number of demonstrations.", param_hint="--n")
    ds = Dataset.open_or_create(out)
    start = len(ds.ids(task=task))
    config = DemonstratorConfig(noise=not no_noise) if no_noise else DemonstratorConfig()
    from .review import QualityAssessor, assess_take, load_rules

    rules = load_rules(ds.path)
    closed_loop = []
    with progress_bar() as bar, QualityAssessor() as qa, ExitStack() as stack:
        job = bar.add_task(f"synth {task}", total=n)
        takes = []
        loop = {}
        if re_aim:
            from .demonstrator import Perturbation, ReaimConfig
            from .sim.observe import BlockObserver

            loop = {"reaim": ReaimConfig(perturbation=Perturbation(fraction=perturb)), "observe": stack.enter_context(BlockObserver()), "on_reaim": closed_loop.append}
        ids = synthesize_dataset(ds, demonstrator_task, n, seed=seed, config=config, start_index=start, progress=lambda k: bar.advance(job, k),
                                 on_take=lambda eid: takes.append(assess_take(ds, eid, qa, rules)), **loop)
    console.print(f"recorded {len(ids)} {task} episodes into {ds.path}")
    if closed_loop:
        tol = loop["reaim"].tolerance_m
        table = Table(title="re-aiming push demonstrator (block watched in the judge's replay)")
        for col in ("demonstrations", "first leg perturbed", "with a corrective leg", "legs (all)", f"block ends within {100 * tol:.0f} cm"):
            table.add_column(col, justify="right")
        table.add_row(str(len(closed_loop)), str(sum(r.perturbed for r in closed_loop)), str(sum(r.extra_legs > 0 for r in closed_loop)),
                      str(sum(len(r.legs) for r in closed_loop)), str(sum(r.final_distance <= tol for r in closed_loop)))
        console.print(table)
    auto = [t for t in takes if t.auto_rejected]
    if auto:
        console.print(f"the quality rules rejected {len(auto)}: " + "; ".join(f"{t.episode} ({t.verdict_reason})" for t in auto))


@app.command()
def info(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    verdict: Optional[str] = typer.Option(None, "--verdict", help="only episodes that are accepted, rejected or unreviewed"),
    limit: int = typer.Option(50, "--limit", help="episodes listed one per row (0 = all); the summary always covers all"),
    check: bool = typer.Option(False, "--check", help="check every episode file, even in a large folder unchanged since its last check"),
) -> None:
    """Print a dataset's catalog as a table and a summary (human vs generated, verdicts, validation); exit 1 if some episode file is damaged."""
    from .dataset import Dataset

    if verdict is not None and verdict not in ("accepted", "rejected", "unreviewed"):
        raise typer.BadParameter("choose accepted, rejected or unreviewed.", param_hint="--verdict")
    ds = Dataset.open(dataset, full_check=check)
    console.print(catalog_table(ds, verdict=verdict, limit=limit or None))
    console.print(summary_table(ds))
    for problem in ds.problems:
        err_console.print(f"error: {problem}", markup=False, highlight=False)
    if ds.problems:
        raise typer.Exit(1)


@app.command()
def quickstart(
    out: Path = typer.Option(Path("quickstart-out"), "--out", help="output folder"),
    n: Optional[int] = typer.Option(None, "--n", help="demonstrations per task [default: 10, quickstart.QUICK_DEMOS]"),
    seed: int = typer.Option(0, "--seed"),
    no_video: bool = typer.Option(False, "--no-video", help="skip rendering the videos"),
) -> None:
    """The embedded default: synthesize, record, process, replay in both judges, plot, render videos."""
    from .quickstart import QUICK_DEMOS, run_quickstart

    n = QUICK_DEMOS if n is None else n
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
    ros_allow: list[str] = typer.Option([], "--ros-allow", help="ROS-TCP client address or network allowed (repeat, or comma-separate); the list is exact: add localhost to keep loopback. Default: loopback only"),
    scene_seed: int = typer.Option(0, "--scene-seed", help="seed of the task scene (block, goal, waypoints) shown in the headset"),
    ik_processes: int = typer.Option(-1, "--ik-processes", help="run the headsets' IK in this many worker processes; 0 = all in the server process; -1 (default) = automatic: beyond 4 headsets, one worker process per core"),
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
        ros_allow=allow, calibration=calibration, operator=operator, scene=scene, ik_processes=None if ik_processes < 0 else ik_processes,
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
robot_app = typer.Typer(no_args_is_help=True, help="The real Fetch over ROS1: safety check, replay, a MuJoCo stand-in (sim-fetch).")
app.add_typer(robot_app, name="robot")


def _check_options(speed: float, margin: float):
    from .ros import CheckOptions

    return CheckOptions(speed=speed, margin=margin).validated()


def plan_table(plan) -> Table:
    """One row per joint of a checked plan (the same numbers as ``--json``)."""
    d = plan.to_dict()
    verdict = "[green]ok[/]" if plan.ok else "[red]REFUSED[/]"
    table = Table(title=f"{plan.episode}: {verdict}  {d['episode_duration']:.1f} s recorded -> {d['duration']:.1f} s planned "
                        f"at speed {plan.options.speed:g}, move to start {d['move_to_start_duration']:.1f} s")
    for col in ("joint", "turns", "travel", "range (rad)", "limits", "vel", "acc", "start vel"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for j in d["joints"]:
        lim = "continuous" if j["continuous"] else f"{j['lower_limit']:.2f}…{j['upper_limit']:.2f}"
        table.add_row(j["joint"].removesuffix("_joint"), f"{j['turns_shifted']:+d}", f"{j['travel']:.2f}", f"{j['min']:.2f}…{j['max']:.2f}", lim,
                      f"{j['peak_velocity_fraction']:.2f}", f"{j['peak_acceleration_fraction']:.2f}", f"{j['start_peak_velocity_fraction']:.2f}")
    table.add_section()
    ev = ", ".join(f"{e['command']} at {e['time']:.2f} s" for e in d["gripper_events"])
    table.caption = f"vel, acc: peak / MoveIt limit (at most --speed); turns: whole turns shifted to the start. Gripper: {ev}"
    return table


def _write_json(path: Path, payload) -> None:
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2))
    console.print(f"wrote {path}")


@robot_app.command("check")
def robot_check(
    source: Path = typer.Argument(..., help="an episode file (.h5) or a dataset folder"),
    speed: float = typer.Option(0.5, "--speed", help="fraction of the MoveIt velocity/acceleration limits"),
    start: Optional[str] = typer.Option(None, "--start", help="measured start joints, 7 comma-separated rad (default: the episode's first sample as the robot reports it)"),
    from_robot: bool = typer.Option(False, "--from-robot", help="read the start from the robot's /joint_states"),
    master: Optional[str] = typer.Option(None, "--master", help="ROS master URI for --from-robot (default ROS_MASTER_URI)"),
    margin: float = typer.Option(0.01, "--margin", help="rad a revolute joint must stay away from its limits"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes of a dataset"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="write the same numbers as JSON"),
) -> None:
    """Plan the trajectory a replay would send to a real Fetch and refuse what the arm must not do (exit 1, one line per reason)."""
    from .ros import load_episodes, parse_joints, plan_episode

    opts = _check_options(speed, margin)
    if start is not None and from_robot:
        raise typer.BadParameter("give --start or --from-robot, not both.", param_hint="--start")
    q0 = parse_joints(start) if start is not None else None
    if from_robot:
        from .ros.client import FetchClient

        q0 = FetchClient(master, name="ardemo_check").wait_for_joints()
    episodes = load_episodes(source, task)
    if not episodes:
        raise typer.BadParameter(f"no episodes in {source}.", param_hint="SOURCE")
    plans = [plan_episode(ep, q0, opts) for _, ep in episodes]
    if len(plans) == 1:
        console.print(plan_table(plans[0]))
    else:
        table = Table(title=f"safety check of {len(plans)} episodes at speed {opts.speed:g}")
        for col in ("episode", "verdict", "recorded s", "planned s", "max vel / limit", "max acc / limit", "reasons"):
            table.add_column(col, justify="right" if col.endswith(("s", "limit")) else "left")
        for p in plans:
            table.add_row(p.episode, "[green]ok[/]" if p.ok else "[red]REFUSED[/]", f"{p.episode_duration:.1f}", f"{p.duration:.1f}",
                          f"{p.peak_velocity.max():.2f}", f"{p.peak_acceleration.max():.2f}", str(len(p.reasons)))
        console.print(table)
    if json_out is not None:
        _write_json(json_out, [p.to_dict() for p in plans] if len(plans) > 1 else plans[0].to_dict())
    refused = [p for p in plans if not p.ok]
    for p in refused:
        for r in p.reasons:
            err_console.print(f"refused: {p.episode}: {r}", markup=False, highlight=False, soft_wrap=True)
    if refused:
        raise typer.Exit(1)


@robot_app.command("replay")
def robot_replay(
    source: Path = typer.Argument(..., help="an episode file (.h5) or a dataset folder (every episode, in turn)"),
    master: Optional[str] = typer.Option(None, "--master", help="ROS master URI, e.g. http://fetch1:11311 (default ROS_MASTER_URI)"),
    speed: float = typer.Option(0.5, "--speed", help="fraction of the MoveIt velocity/acceleration limits"),
    real: bool = typer.Option(False, "--real", help="allow moving a robot that does not declare itself simulated"),
    gripper_effort: float = typer.Option(0.0, "--gripper-effort", help="gripper max_effort in N (0 = the gripper's maximum)"),
    margin: float = typer.Option(0.01, "--margin", help="rad a revolute joint must stay away from its limits"),
    sim_scene: bool = typer.Option(False, "--sim-scene", help="sim-fetch only: place each episode's scene first and report the task's verdict"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes of a dataset"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="write the results as JSON"),
) -> None:
    """Replay episodes on a Fetch through its standard controllers (ROS1 actions), after the safety check."""
    from .ros import load_episodes
    from .ros.client import FetchClient
    from .ros.errors import CheckFailed, GoalFailed
    from .ros.replay import replay_on_robot

    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C must stop the arm, also from a background job
    opts = _check_options(speed, margin)
    episodes = load_episodes(source, task)
    if not episodes:
        raise typer.BadParameter(f"no episodes in {source}.", param_hint="SOURCE")
    client = FetchClient(master)
    results, failures = [], []
    with progress_bar() as bar:
        for path, ep in episodes:
            if sim_scene:
                client.load_scene(str(path.resolve()), ep.id)
            job = bar.add_task(f"replay {ep.id}", total=1000)
            try:
                r = replay_on_robot(client, ep, opts, real=real, gripper_effort=gripper_effort, judge=sim_scene,
                                    progress=lambda f, job=job: bar.update(job, completed=int(1000 * f)))
                results.append(r.to_dict())
            except (CheckFailed, GoalFailed) as exc:
                if len(episodes) == 1:
                    raise
                failures.append(f"{ep.id}: {exc}")
                results.append({"episode": ep.id, "task": ep.task, "error": str(exc), "success": False if sim_scene else None})
    table = Table(title=f"replay of {len(episodes)} episodes on {client.master}")
    for col in ("episode", "arm", "planned s", "final error rad", "gripper", "task success"):
        table.add_column(col, justify="right" if col.endswith(("s", "rad")) else "left")
    for r in results:
        grip = ", ".join(f"{g['command']}:{g['state'].lower()}{' (stalled)' if g.get('stalled') else ''}" for g in r.get("gripper", []))
        ok = r.get("success")
        table.add_row(r["episode"], r.get("arm_state", "[red]failed[/]"), f"{r.get('duration', 0):.1f}",
                      f"{r['final_error']:.4f}" if r.get("final_error") is not None else "", grip,
                      "" if ok is None else ("[green]yes[/]" if ok else "[red]no[/]"))
    console.print(table)
    if sim_scene:
        n_ok = sum(bool(r.get("success")) for r in results)
        console.print(f"task success in sim-fetch: {n_ok}/{len(results)}")
    if json_out is not None:
        _write_json(json_out, results)
    for f in failures:
        err_console.print(f"failed: {f}", markup=False, highlight=False, soft_wrap=True)
    if failures:
        raise typer.Exit(1)


@robot_app.command("sim-fetch")
def robot_sim_fetch(
    task: str = typer.Option("pick_place", "--task", help="scene to simulate when no --scene is given"),
    scene: Optional[Path] = typer.Option(None, "--scene", help="an episode file whose block / goal / waypoints to place"),
    time_scale: float = typer.Option(1.0, "--time-scale", help="simulated seconds per wall second (ROS time is the sim's /clock); 0 = as fast as possible"),
    trace: Optional[Path] = typer.Option(None, "--trace", help="write desired and measured joints per tick (CSV)"),
    master: Optional[str] = typer.Option(None, "--master", help="ROS master URI (default ROS_MASTER_URI)"),
) -> None:
    """A ROS node standing in for a Fetch's arm and gripper controllers, backed by ardemo's MuJoCo Fetch."""
    from .ros.client import connect_master
    from .ros.simfetch import SimFetchOptions, run_sim_fetch

    _check_task(task)
    uri = connect_master(master)
    console.print(f"sim-fetch on {uri}: {task if scene is None else scene}, time scale {time_scale:g}" + (f", trace {trace}" if trace else ""))
    run_sim_fetch(SimFetchOptions(task=task, scene=None if scene is None else str(scene), time_scale=time_scale, trace=None if trace is None else str(trace)))

# --- end of section ---


# --- review commands (issue 12: review, view) ---
# (add this section's commands below this line)


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def review_table(rows: list[dict], title: str) -> Table:
    """Episodes with their verdicts and quality flags (``ardemo review``)."""
    table = Table(title=title)
    cols = ("episode", "task", "source", "operator", "duration s", "verdict", "reason", "tracked", "reachable",
            "IK p95 mm", "vel-limited", "success")
    for c in cols:
        table.add_column(c, justify="right" if c in ("duration s", "tracked", "reachable", "IK p95 mm", "vel-limited") else "left")
    for r in rows:
        q = r["quality"] or {}
        ok = q.get("success")
        table.add_row(
            r["id"], r["task"], r["source"], r["operator"], f"{r['duration_s']:.1f}", verdict_text(r["verdict"]),
            r["verdict_reason"], _pct(q.get("tracked_fraction")), _pct(q.get("reachable_fraction")),
            "-" if q.get("ik_error_p95_m") is None else f"{1000 * q['ik_error_p95_m']:.1f}",
            _pct(q.get("velocity_limited_fraction")),
            "-" if ok is None else ("[green]yes[/]" if ok else "[red]no[/]"),
        )
    return table


def _ids(values: list[str]) -> list[str]:
    return [i.strip() for v in values for i in v.split(",") if i.strip()]


@app.command()
def review(
    dataset: Path = typer.Argument(..., help="dataset folder"),
    accept: list[str] = typer.Option([], "--accept", help="episode id to accept (repeat, or comma-separate)"),
    reject: list[str] = typer.Option([], "--reject", help="episode id to reject (repeat, or comma-separate); needs --reason"),
    clear: list[str] = typer.Option([], "--clear", help="episode id whose verdict to clear (back to unreviewed)"),
    reason: str = typer.Option("", "--reason", help="why the episodes are rejected"),
    by: str = typer.Option("", "--by", help="who judges (recorded with the verdict; default: $USER)"),
    assess: bool = typer.Option(False, "--assess", help="compute the quality flags of episodes that have none (and apply the rules of DATASET/review.json)"),
    task: Optional[str] = typer.Option(None, "--task", help="list only this task's episodes"),
    operator: Optional[str] = typer.Option(None, "--operator", help="list only this operator's episodes"),
    source: Optional[str] = typer.Option(None, "--source", help="list only episodes of this source"),
    verdict: Optional[str] = typer.Option(None, "--verdict", help="list only accepted, rejected or unreviewed episodes"),
) -> None:
    """Judge takes: accept or reject them (with a reason); without flags, a table of the episodes
    with their verdicts and quality flags."""
    import os

    from .dataset import Dataset
    from .review import assess_missing, review_rows, set_verdicts

    actions = [(v, _ids(x)) for v, x in (("accepted", accept), ("rejected", reject), (None, clear)) if x]
    if len(actions) > 1:
        raise typer.BadParameter("give one of --accept, --reject or --clear per call.", param_hint="--accept/--reject/--clear")
    if reason and not reject:
        raise typer.BadParameter("is only used with --reject.", param_hint="--reason")
    ds = Dataset.open(dataset)
    if assess:
        with progress_bar() as bar:
            job = bar.add_task("quality flags", total=len(ds.ids()))
            done = assess_missing(ds, progress=lambda k: bar.advance(job, k))
        auto = [t.episode for t in done if t.auto_rejected]
        console.print(f"assessed {len(done)} episodes" + (f"; the rules rejected {len(auto)}: {', '.join(auto)}" if auto else ""))
    if actions:
        v, ids = actions[0]
        set_verdicts(ds, ids, v, reason=reason, by=by or os.environ.get("USER", ""))
        console.print(f"{v or 'cleared'}: {len(ids)} episode{'s' if len(ids) != 1 else ''} in {ds.path}")
    rows = review_rows(ds, task=task, operator=operator, source=source, verdict=verdict)
    if actions:
        changed = set(actions[0][1])
        rows = [r for r in rows if r["id"] in changed]
    console.print(review_table(rows, f"{ds.path}  ({len(rows)} episodes)"))


@app.command()
def view(
    target: Path = typer.Argument(..., help="dataset folder, or an episode file DATASET/episodes/<id>.h5"),
    out: Optional[Path] = typer.Option(None, "--out", help=".rrd file to save (default: open a viewer where a display is, else save <name>.rrd here)"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes (datasets)"),
    no_robot: bool = typer.Option(False, "--no-robot", help="skip the robot meshes (smaller file)"),
) -> None:
    """Look at episodes in Rerun: hand, EE path, key points, gripper, joints, scene and the robot, on each episode's own timeline."""
    from .viz.rerun_log import quiet_rerun_env, require_rerun, view_episodes, view_target, viewer_available

    if task is not None:
        _check_task(task)
    quiet_rerun_env()  # before rerun is imported: no analytics, nothing written to ~/.config/rerun
    require_rerun()
    ds, ids = view_target(target, task=task)
    spawn = out is None and viewer_available()
    if out is None and not spawn:
        out = Path.cwd() / f"{ids[0] if target.suffix == '.h5' else ds.path.resolve().name}.rrd"
    with progress_bar() as bar:
        job = bar.add_task("log to Rerun", total=len(ids))
        res = view_episodes((ds.load(i) for i in ids), out, spawn=spawn, recording_name=ds.name, robot=not no_robot,
                            progress=lambda k: bar.advance(job, k))
    if res["spawned"]:
        console.print(f"sent {len(res['episodes'])} episodes to a Rerun viewer")
    if res["out"]:
        console.print(f"{len(res['episodes'])} episodes saved to {res['out']} (open it with: rerun {res['out']})")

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
    policy: str = typer.Option("bc", "--policy", help="bc (MLP on the current observation), bc-chunk (predicts a chunk of future actions) or bc-gmm (a mixture over the chunk, mode committed per chunk, phase inputs, grip-point targets)"),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="passes over the training samples; default 100 (bc-gmm trains push 200)"),
    seed: int = typer.Option(0, "--seed", help="seeds weight init and shuffling (same seed, same weights)"),
    accepted_only: bool = typer.Option(False, "--accepted-only", help="only episodes reviewed as accepted (default: accepted and unreviewed; rejected never)"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes (default: one policy per task in the dataset)"),
    config: Optional[Path] = typer.Option(None, "--config", help="repeat the run a config.json describes (dataset, episodes, settings)"),
    action_space: Optional[str] = typer.Option(None, "--action-space", help="joints (joint targets) or ee (grip-point targets, IK in the runner); default: bc-gmm ee, the others joints"),
    inputs: Optional[str] = typer.Option(None, "--inputs", help="all (the whole observation) or relative (translation-invariant features only); default: bc-gmm relative, the others all"),
    symmetry: Optional[str] = typer.Option(None, "--symmetry", help="also train on the samples' images: none, mirror (y -> -y), c4 (4 rotations) or d4 (the square's 8 symmetries; c4 and d4 need --inputs relative --action-space ee); default: bc-gmm d4, the others none"),
) -> None:
    """Train behaviour-cloning policies (one per task) on a dataset's demonstrations."""
    from .learn.policy import ACTION_SPACES, INPUTS, POLICIES, PolicyConfig
    from .learn.symmetry import SYMMETRIES
    from .learn.train import TrainConfig, train_from_config, train_run

    if config is None and dataset is None:
        raise typer.BadParameter("give a DATASET folder, or --config of a run to repeat.", param_hint="DATASET")
    if policy not in POLICIES:
        raise typer.BadParameter(f"choose {' or '.join(POLICIES)}.", param_hint="--policy")
    if action_space is not None and action_space not in ACTION_SPACES:
        raise typer.BadParameter(f"choose {' or '.join(ACTION_SPACES)}.", param_hint="--action-space")
    if inputs is not None and inputs not in INPUTS:
        raise typer.BadParameter(f"choose {' or '.join(INPUTS)}.", param_hint="--inputs")
    if symmetry is not None and symmetry not in SYMMETRIES:
        raise typer.BadParameter(f"choose {', '.join(SYMMETRIES)}.", param_hint="--symmetry")
    if task is not None:
        _check_task(task)
    with progress_bar() as bar:
        build, epoch, on_selected = _train_progress(bar)
        if config is not None:
            report = train_from_config(config, out, progress=epoch, build_progress=build)
        else:
            chosen = {k: v for k, v in (("action_space", action_space), ("inputs", inputs)) if v is not None}
            pol = PolicyConfig.for_kind(policy, **chosen)
            report = train_run(dataset, out, pol, TrainConfig.for_policy(pol, epochs=epochs, seed=seed, symmetry=symmetry), accepted_only=accepted_only,
                               task=task, progress=epoch, build_progress=build, on_selected=on_selected)
    if report.selection_summary:
        console.print(report.selection_summary)
    for d in report.drops:
        console.print(f"dropped {d.id} ({d.task}): {d.reason}", markup=False, highlight=False)
    table = Table(title=f"trained {policy if config is None else 'as configured'} → {report.run}")
    for col in ("task", "demos", "samples", "epochs", "loss first → last", "train s (cpu s)"):
        table.add_column(col, justify="left" if col == "task" else "right")
    for r in report.tasks:
        table.add_row(r.task, str(r.episodes), str(r.samples), str(r.epochs), f"{r.first_loss:.4f} → {r.final_loss:.4f}", f"{r.seconds:.1f} ({r.cpu_seconds:.1f})")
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
    workers: Optional[int] = typer.Option(None, "--workers", help="worker processes (default: one per core; 1 = in this process)"),
    ray: Optional[str] = typer.Option(None, "--ray", help="fan out on Ray: local, or a cluster address host:port"),
) -> None:
    """Evaluate a trained policy in closed loop in the gymnasium env of its task."""
    import json

    import numpy as np

    from .learn.evaluate import evaluate, success_rate

    _check_task(task)
    if episodes <= 0:
        raise typer.BadParameter("must be a positive number of episodes.", param_hint="--episodes")
    with fanout(workers, ray, episodes) as ex, progress_bar() as bar:
        job = bar.add_task(f"eval {task} ({ex.describe()})", total=episodes)
        rows = evaluate(run, task, episodes=episodes, seed=seed, save_rollouts=save_rollouts, video_dir=video, videos=videos,
                        progress=lambda k: bar.advance(job, k), executor=ex)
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


@app.command()
def export(
    dataset: Path = typer.Argument(..., help="dataset folder (raw or processed episodes)"),
    fmt: str = typer.Option(..., "--format", help="robomimic (HDF5 file), lerobot (v3.0 folder), rosbag or mcap (folder, one ROS1 file per episode)"),
    out: Path = typer.Option(..., "--out", help="file (robomimic) or folder (the others) to create; never replaced"),
    accepted_only: bool = typer.Option(False, "--accepted-only", help="only episodes reviewed as accepted (default: accepted and unreviewed; rejected never)"),
    task: Optional[str] = typer.Option(None, "--task", help="only this task's episodes (robomimic and lerobot hold one task)"),
    fps: Optional[int] = typer.Option(None, "--fps", help="lerobot: frames per second (default 25, the policies' control rate)"),
) -> None:
    """Export episodes for robomimic, LeRobot or ROS (bag / MCAP); see docs/export.md."""
    from .dataset import Dataset
    from .export import FORMATS, export_dataset

    if fmt not in FORMATS:
        raise typer.BadParameter(f"choose one of {', '.join(FORMATS)}.", param_hint="--format")
    if task is not None:
        _check_task(task)
    ds = Dataset.open(dataset)
    with progress_bar() as bar:
        job = bar.add_task(f"export ({fmt})", total=None)
        result = export_dataset(
            ds, fmt, out, accepted_only=accepted_only, task=task, fps=fps,
            progress=lambda done, total: bar.update(job, completed=done, total=total),
        )
    if result.skipped:
        console.print(result.skipped)
    for eid, reason in result.dropped.items():
        console.print(f"[yellow]dropped[/] {eid}: {reason}")
    unit = "messages" if fmt in ("rosbag", "mcap") else "steps"
    table = Table(title=f"{fmt} export of {ds.path}")
    for col in ("episodes", "dropped", unit, "files"):
        table.add_column(col, justify="right")
    table.add_row(str(len(result.episodes)), str(len(result.dropped)), str(sum(result.samples)), str(len(result.files)))
    console.print(table)
    console.print(f"export written to {result.path}")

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
