"""Task success of processed episodes replayed over ROS1 on sim-fetch (issue 9's 20-per-task figure).

For each task: ``ardemo synth --n N`` + ``ardemo process``, then the same processed episodes are
replayed twice:

* baseline: in process, in ardemo's joint-driven MuJoCo replay at the episode's own timing
  (``ardemo.sim.replay_dataset(judge="ardemo")``);
* over ROS: a real rosmaster on loopback, ``ardemo robot sim-fetch --time-scale K`` and
  ``ardemo robot replay DATASET --sim-scene`` (safety check, move-to-start, timed trajectory at
  ``--speed`` x the MoveIt limits, gripper goals; the task's own verdict in sim-fetch).

Prints success per task for both and their ratio, the wall time of each path, and writes the
figure of commanded vs measured joints of the last pick_place episode (``--figure``).

    .venv/bin/python bench/ros_replay_success.py --n 20 --figure docs/img/sim_fetch_tracking.png
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ARDEMO = str(Path(sys.executable).with_name("ardemo"))
TASKS = ("reach3", "push", "pick_place")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="episodes per task")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--time-scale", type=float, default=10.0)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="folder for the datasets and logs (default: a temp folder)")
    args = ap.parse_args()

    from ardemo.ros.local import LocalRos
    from ardemo.sim import replay_dataset

    root = args.out or Path(tempfile.mkdtemp(prefix="ros-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for task in TASKS:
        subprocess.run([ARDEMO, "synth", "--task", task, "--n", str(args.n), "--out", str(root / "raw"), "--seed", str(args.seed)], check=True, capture_output=True)
    subprocess.run([ARDEMO, "process", str(root / "raw"), "--out", str(root / "proc")], check=True, capture_output=True)
    print(f"synthesized and processed {args.n} per task in {time.perf_counter() - t0:.0f} s -> {root / 'proc'}")

    t0 = time.perf_counter()
    base = replay_dataset(root / "proc", judge="ardemo")
    base_wall = time.perf_counter() - t0

    t0 = time.perf_counter()
    with LocalRos(root / "ros") as ros:
        ros.start_sim_fetch("--time-scale", str(args.time_scale), "--trace", str(root / "trace.csv"))
        proc = subprocess.run([ARDEMO, "robot", "replay", str(root / "proc"), "--sim-scene", "--speed", str(args.speed),
                               "--json", str(root / "ros.json")], env={**ros.env, "COLUMNS": "160"}, capture_output=True, text=True)
    ros_wall = time.perf_counter() - t0
    if not (root / "ros.json").exists():
        sys.exit(f"the ROS replay failed: {proc.stderr}")
    rows = json.loads((root / "ros.json").read_text())
    sim_s = sum(r.get("duration", 0.0) + r.get("move_to_start", 0.0) for r in rows)

    print(f"\n{'task':<11} {'n':>3} {'in-process':>11} {'sim-fetch/ROS':>14} {'ratio':>6}")
    for task in TASKS:
        b = [r for r in base if r.task == task]
        s = [r for r in rows if r["task"] == task]
        sb = sum(r.success for r in b) / len(b)
        ss = sum(bool(r.get("success")) for r in s) / len(s)
        print(f"{task:<11} {len(s):>3} {sb:>10.0%} {ss:>13.0%} {ss / sb if sb else float('nan'):>6.2f}")
    failed = [r for r in rows if not r.get("success")]
    for r in failed:
        print(f"  not successful: {r['episode']}: {r.get('error') or r.get('distance')}")
    print(f"\nwall: in-process replay {base_wall:.0f} s, ROS replay {ros_wall:.0f} s (ratio {ros_wall / base_wall:.2f}); "
          f"{sim_s:.0f} s of robot time replayed at time scale {args.time_scale:g} "
          f"(effective {sim_s / ros_wall:.1f}x real time)")
    if args.figure is not None:
        from ardemo.ros.figure import plot_trace, read_trace

        _, scenes = read_trace(root / "trace.csv")
        pick = [s for s in scenes if s.startswith("pick_place")]
        out = plot_trace(root / "trace.csv", args.figure, scene=pick[-1] if pick else None)
        print(f"figure: {out}")


if __name__ == "__main__":
    main()
