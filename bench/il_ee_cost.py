"""CPU per control step of a policy with grip-point targets (IK in the runner) against joint targets.

    .venv/bin/python bench/il_ee_cost.py --base RUN_JOINTS --ee RUN_EE --task push --episodes 5

Loads both runs (trained on the same task, e.g. by ``bench/il_tune.py``), rolls each out on the
same first ``--episodes`` evaluation scenes of the bench (evaluation seed 1000) in this one
process, and times every ``PolicyRunner.act`` call with the process's CPU clock: the network
forward pass, the chunk ensembling and, for ``action_space="ee"``, the IK step that turns the
Cartesian target into a joint target. The physics (``env.step``) is not counted. Prints the
median and p99 CPU milliseconds per step of each run, the ratio to the joint-target baseline
measured in the same process, and the ee run's median IK position error (how well the commanded
joint target meets the predicted grip point).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import il  # noqa: E402  (bench/il.py: the evaluation seed)


def time_acts(run: Path, task: str, episodes: int, steps: int) -> tuple[np.ndarray, list[float]]:
    """CPU seconds of every ``act`` call over ``episodes`` rollouts of at most ``steps`` steps,
    and (ee runs) the IK position error of every step (m)."""
    from ardemo.learn.evaluate import eval_scenes, load_policy
    from ardemo.robot.fetch import HOME_JOINTS
    from ardemo.sim.env import FetchJointEnv

    import torch

    torch.set_num_threads(1)
    pol = load_policy(run, task)
    env = FetchJointEnv(task, control_dt=pol.spec.control_dt)
    cpu, ik_err = [], []
    try:
        for _, scene in eval_scenes(task, episodes, il.EVAL_SEED, pol.train_scenes):
            env.reset(options={"scene": scene, "joints": HOME_JOINTS})
            pol.runner.reset()
            for _ in range(steps):
                obs = pol.spec.observe(env.sim, env.tracker.n_reached)
                c0 = time.process_time()
                a = pol.runner.act(obs, env.sim.target)
                cpu.append(time.process_time() - c0)
                if pol.runner.last_ik is not None:
                    ik_err.append(float(pol.runner.last_ik.pos_error))
                env.step(a)
    finally:
        env.close()
    return np.array(cpu), ik_err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=Path, required=True, help="a run with joint targets (the baseline)")
    ap.add_argument("--ee", type=Path, required=True, help="a run with action_space=ee")
    ap.add_argument("--task", default="push", choices=il.TASKS)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console
    from rich.table import Table

    base, _ = time_acts(args.base, args.task, args.episodes, args.steps)
    ee, err = time_acts(args.ee, args.task, args.episodes, args.steps)
    table = Table(title=f"CPU per control step ({args.task}, {args.episodes} scenes x {args.steps} steps, one torch thread)")
    for c in ("run", "action space", "median ms", "p99 ms", "ratio (median)", "IK position error, median mm"):
        table.add_column(c, justify="left" if c in ("run", "action space") else "right")
    for run, space, t, e in ((args.base, "joints", base, None), (args.ee, "ee", ee, err)):
        table.add_row(run.name, space, f"{1e3 * np.median(t):.2f}", f"{1e3 * np.percentile(t, 99):.2f}",
                      f"{np.median(t) / np.median(base):.2f}x", "-" if not e else f"{1e3 * np.median(e):.3f}")
    Console(width=160).print(table)


if __name__ == "__main__":
    main()
