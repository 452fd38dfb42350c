"""Why BC policies fail: the failed closed-loop episodes of bench/il.py runs, by phase, with a figure.

    nice -n 15 .venv/bin/python bench/il_failures.py --out /tmp/ardemo-il-bench            # paper bc-chunk, seed 0
    .venv/bin/python bench/il_failures.py --out /tmp/ardemo-il-bench --variant raw --policy bc
    .venv/bin/python bench/il_failures.py --out DIR --policy bc-gmm --tasks reach3,pick_place   # -> il_failures_bc-gmm.png

Re-runs the evaluation of one bench run per task (the same 50 scenes, evaluation seed 1000, so
the verdicts must equal the bench's: checked, and a mismatch is reported), turns every rollout
into an episode (``ardemo.learn.evaluate.rollout_episode``) and replays it with the judge's
replay, reading the grip point and the block at every control step. Each failure is put in one
phase class:

* reach3: ``stalled short of waypoint k`` (the policy came to rest: the episode ended early) or
  ``timed out before waypoint k``;
* push: ``arm ran away`` (the grip point ended > 30 cm from the block), ``never moved the block``
  (< 1 cm), ``pushed the block, off the goal``;
* pick_place: ``arm ran away``, ``never closed the gripper``, ``closed, never lifted the block``
  (the block never rose 2 cm), ``lifted, not placed`` (carried or dropped, never released within
  5 cm).

Prints a table of the classes per task and writes ``il_failures.png`` (class counts; top-down
grip-point paths of the failures) into ``--plots``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import il  # noqa: E402  (bench/il.py: the run keys and the evaluation seed)

RUNAWAY_M = 0.30
MOVED_M = 0.01
LIFTED_M = 0.02


def trace(task: str, run: Path, n: int) -> list[dict]:
    """Evaluate ``run`` on the bench's ``n`` scenes and replay each rollout, recording per control
    step the grip point and block (base frame, m)."""
    from ardemo.learn.evaluate import HORIZON_FACTOR, eval_scenes, load_policy, rollout, rollout_episode
    from ardemo.robot.kinematics import FetchKinematics
    from ardemo.sim import replay_episode
    from ardemo.sim.env import MAX_EPISODE_STEPS, FetchJointEnv

    import torch

    torch.set_num_threads(1)  # as ardemo eval's workers: the same arithmetic, so the same verdicts (and no thread contention)
    pol = load_policy(run, task)
    horizon = min(MAX_EPISODE_STEPS, int(np.ceil(HORIZON_FACTOR * pol.max_steps)))
    env = FetchJointEnv(task, control_dt=pol.spec.control_dt)
    kin = FetchKinematics()
    out = []
    try:
        for i, (_, scene) in enumerate(eval_scenes(task, n, il.EVAL_SEED, pol.train_scenes)):
            ro = rollout(pol, env, scene, horizon)
            ep = rollout_episode(pol, ro, scene, kin)
            grip, block = [], []
            every = max(1, int(round(pol.spec.control_dt / env.sim.model.opt.timestep)))
            calls = [0]

            def rec(sim, calls=calls, grip=grip, block=block):
                if calls[0] % every == 0:
                    grip.append(sim.grip_pos().copy())
                    block.append(sim.block_pos().copy() if sim.has_block else np.full(3, np.nan))
                calls[0] += 1

            replay_episode(ep, env=env, on_physics_step=rec, kinematics=kin)
            out.append({"episode": i, "success": ro.success, "steps": ro.steps, "horizon": horizon, "final_distance": ro.final_distance,
                        "gripper": ro.gripper, "grip": np.array(grip), "block": np.array(block), "scene": scene})
    finally:
        env.close()
    return out


def classify(task: str, r: dict) -> str:
    """The phase class of one failed episode (see the module docstring)."""
    grip, block, scene = r["grip"], r["block"], r["scene"]
    stalled = r["steps"] < r["horizon"]
    if task == "reach3":
        wps = np.asarray(scene["waypoints"])
        k = 0
        for g in grip:  # waypoints in order, 2 cm
            if k < len(wps) and np.linalg.norm(g - wps[k]) <= 0.02:
                k += 1
        return f"{'stalled short of' if stalled else 'timed out before'} waypoint {min(k + 1, len(wps))}"
    b0 = np.asarray(scene["block_pos"])
    if np.linalg.norm(grip[-1] - block[-1]) > RUNAWAY_M:
        return "arm ran away"
    if task == "push":
        return "never moved the block" if np.linalg.norm(block[-1, :2] - b0[:2]) < MOVED_M else "pushed the block, off the goal"
    if not r["gripper"].any():
        return "never closed the gripper"
    if np.max(block[:, 2] - b0[2]) < LIFTED_M:
        return "closed, never lifted the block"
    return "lifted, not placed"


def release_summary(rs: list[dict]) -> str:
    """pick_place: how many failures opened the gripper with the block more than 5 cm from the
    goal (an early release), and the carry (control steps from the first close to the next open)
    and the block's highest lift in those episodes against the successes'."""
    def carry(r: dict) -> tuple[int, float] | None:
        g = r["gripper"].astype(int)
        ch = np.flatnonzero(np.diff(g) != 0) + 1
        if len(ch) < 2:
            return None
        c, o = int(ch[0]), int(ch[1])
        lift = float(np.max(r["block"][c:o + 1, 2]) - np.asarray(r["scene"]["block_pos"])[2])
        away = np.linalg.norm(r["block"][min(o, len(r["block"]) - 1)] - np.asarray(r["scene"]["goal_pos"])) > 0.05
        return (o - c, lift) if away or r["success"] else None

    early = [c for r in rs if not r["success"] and (c := carry(r)) is not None]
    ok = [c for r in rs if r["success"] and (c := carry(r)) is not None]
    if not early or not ok:
        return f"pick_place: {len(early)} failures opened the gripper more than 5 cm from the goal."
    return (f"pick_place: {len(early)} of {sum(not r['success'] for r in rs)} failures opened the gripper more than 5 cm from the goal, "
            f"after a carry of {np.median([c for c, _ in early]):.0f} steps (median; successes {np.median([c for c, _ in ok]):.0f}) "
            f"with the block lifted {100 * np.median([x for _, x in early]):.1f} cm (successes {100 * np.median([x for _, x in ok]):.1f} cm).")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-il-bench"))
    ap.add_argument("--variant", default="paper")
    ap.add_argument("--policy", default="bc-chunk")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=il.EVAL_EPISODES)
    ap.add_argument("--tasks", default=",".join(il.TASKS), help="comma list of tasks to analyse")
    ap.add_argument("--plots", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "img")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console
    from rich.table import Table

    console = Console(width=160)
    table = Table(title=f"why {args.variant} {args.policy} (seed {args.seed}) fails: failed episodes of {args.episodes} by phase")
    for c in ("task", "success", "failure class", "episodes", "median final distance cm"):
        table.add_column(c, justify="left" if c in ("task", "failure class") else "right")
    traces = {}
    for task in [t for t in args.tasks.split(",") if t]:
        key = il.job_key(args.variant, task, args.policy, args.seed, il.N_DEMOS)
        run = args.out / "runs" / key
        if not run.exists():
            console.print(f"{run} does not exist; run bench/il.py first.")
            continue
        rs = trace(task, run, args.episodes)
        traces[task] = rs
        res = args.out / "results" / f"{key}.json"
        if res.exists() and args.episodes == il.EVAL_EPISODES:
            bench = [row["success"] for row in json.loads(res.read_text())["rows"]]
            same = sum(a == r["success"] for a, r in zip(bench, rs))
            if same != len(rs):
                console.print(f"[yellow]{key}: {len(rs) - same} verdicts differ from the bench's results[/]")
        fails = [r for r in rs if not r["success"]]
        classes = Counter(classify(task, r) for r in fails)
        table.add_row(task, f"{sum(r['success'] for r in rs)}/{len(rs)}", "", "", "")
        for cls, cnt in classes.most_common():
            d = [100 * r["final_distance"] for r in fails if classify(task, r) == cls]
            table.add_row("", "", cls, str(cnt), f"{np.median(d):.1f}")
    console.print(table)
    if "pick_place" in traces:
        console.print(release_summary(traces["pick_place"]))
    if traces:
        name = "il_failures.png" if args.policy == "bc-chunk" else f"il_failures_{args.policy}.png"
        _plot(traces, args.plots / name, f"{args.variant} {args.policy}, seed {args.seed}")


def _plot(traces: dict[str, list[dict]], path: Path, what: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(traces)
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.6 * len(tasks), 8.2), squeeze=False)
    for j, task in enumerate(tasks):
        fails = [r for r in traces[task] if not r["success"]]
        classes = Counter(classify(task, r) for r in fails)
        names = [c for c, _ in classes.most_common()]
        colours = {c: plt.cm.tab10(i) for i, c in enumerate(names)}
        ax = axes[0, j]
        ax.barh(range(len(names)), [classes[c] for c in names], color=[colours[c] for c in names])
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(f"failed episodes (of {len(traces[task])})")
        ax.set_title(f"{task}: {len(traces[task]) - len(fails)}/{len(traces[task])} succeed")
        ax = axes[1, j]
        for r in fails[:12]:
            c = colours[classify(task, r)]
            ax.plot(r["grip"][:, 0], r["grip"][:, 1], color=c, lw=0.8, alpha=0.8)
            sc = r["scene"]
            if task == "reach3":
                w = np.asarray(sc["waypoints"])
                ax.plot(w[:, 0], w[:, 1], "x", color=c, ms=5)
            else:
                ax.plot(*np.asarray(sc["block_pos"])[:2], "s", color=c, ms=5, mfc="none")
                ax.plot(*np.asarray(sc["goal_pos"])[:2], "*", color=c, ms=8)
                ax.plot(r["block"][:, 0], r["block"][:, 1], ":", color=c, lw=1.2)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m, base frame)")
        ax.set_ylabel("y (m)")
        ax.set_title("grip point of up to 12 failures (" + ("x: waypoints" if task == "reach3" else "square: block start, star: goal, dotted: block") + ")", fontsize=8)
    fig.suptitle(f"closed-loop failures of {what} (25 demonstrations, evaluation seed {il.EVAL_SEED})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
