"""Replay episodes: our joint-driven env (the paper's method) and the stock envs (the judge).

Our replay (``judge="ardemo"``) is the paper's: the actions are the deltas of ``/joints`` between
consecutive samples plus the gripper, executed at the episode's own timing: for the interval
``t[i-1] -> t[i]`` the physics is stepped ``(t[i] - t[i-1]) / 2 ms`` times while the joint target
moves linearly from ``j[i-1]`` to ``j[i]`` (so the delta of a downsampled episode, whose samples are
further apart, is spread over the whole interval instead of being a jump). The arm starts at
``j[0]`` with the gripper open; after the last sample the target is held for ``settle`` seconds
(so a released block lands) and the task's criterion is read.

The stock replay (``judge="gymnasium"``) is :class:`~ardemo.sim.stock.StockJudge`. Whole datasets:
:func:`~ardemo.sim.batch.replay_dataset`.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..errors import ArdemoError, TaskError
from ..robot.kinematics import FetchKinematics
from .criteria import waypoint_arrivals
from .env import FetchJointEnv
from .scene import FetchSim, check_task
from .stock import STOCK_DT, StockJudge

JUDGES: tuple[str, ...] = ("ardemo", "gymnasium")
SETTLE = 0.5
"""s of holding still after the last sample before success is read."""


@dataclass
class ReplayResult:
    """The outcome of replaying one episode with one judge (base frame, SI units).

    Attributes:
        episode, task: the episode's id and task.
        judge: ``ardemo`` (our joint-driven env) or ``gymnasium`` (the stock env).
        success: the judge's verdict.
        final_distance: push/pick_place: block to goal at the end (m); reach3: the largest over
            the waypoints of the closest approach of the grip (ardemo) or of the grip's distance
            at the arrival (gymnasium).
        max_joint_error: ardemo: largest |q_sim - q_cmd| over joints and samples (rad); NaN for
            the stock env (it is not driven at the joints).
        max_grip_error: largest distance between the simulated grip and FK of the commanded
            joints (m).
        duration: episode time replayed (s, first to last sample).
        n_samples: samples in the episode.
        processed: the episode is a processed (downsampled) one.
        wall_s: wall-clock seconds the replay took.
        waypoint_success: reach3: per waypoint, in order.
        clipped_samples: ardemo: samples whose joint delta exceeded the Fetch velocity limits over
            their interval and was cut (0 for a feasible recording).
        block_start, goal: where the block started and the goal was in the judge's sim (base frame),
            to check the scene was reproduced.
    """

    episode: str
    task: str
    judge: str
    success: bool
    final_distance: float
    max_joint_error: float
    max_grip_error: float
    duration: float
    n_samples: int
    processed: bool
    wall_s: float
    waypoint_success: list[bool] = field(default_factory=list)
    clipped_samples: int = 0
    block_start: list[float] | None = None
    goal: list[float] | list[list[float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN becomes None)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and not np.isfinite(v):
                d[k] = None
        return d


def is_processed(ep: Episode) -> bool:
    """Whether the episode is a processed (derived) one."""
    return ep.meta.processing is not None or bool(ep.meta.parent)


def _check(ep: Episode) -> None:
    check_task(ep.task)
    if len(ep) < 2:
        raise ArdemoError(f"episode {ep.id} has fewer than two samples; nothing to replay.")
    if ep.joints.shape != (len(ep), 7) or not np.all(np.isfinite(ep.joints)):
        raise ArdemoError(f"episode {ep.id} has no finite (N, 7) /joints to replay.")
    if not np.all(np.diff(ep.time) > 0):
        raise ArdemoError(f"episode {ep.id} has times that do not strictly increase.")


def replay_episode(
    ep: Episode,
    env: FetchJointEnv | None = None,
    settle: float = SETTLE,
    on_physics_step: Callable[[FetchSim], None] | None = None,
    kinematics: FetchKinematics | None = None,
) -> ReplayResult:
    """Replay ``ep`` in our joint-driven env (see the module docstring) and judge it."""
    _check(ep)
    wall0 = _time.perf_counter()
    env = env or FetchJointEnv(ep.task)
    if env.task != ep.task:
        raise TaskError(f"episode {ep.id} is a {ep.task} episode; the env is {env.task}.")
    kin = kinematics or FetchKinematics()
    joints = np.asarray(ep.joints, dtype=np.float64)
    t = np.asarray(ep.time, dtype=np.float64)
    closed = np.asarray(ep.gripper).astype(bool)
    fk = kin.fk_many(joints)[0]
    _, info = env.reset(options={"scene": ep.scene, "joints": joints[0]})
    sim = env.sim
    block0 = sim.block_pos().tolist() if sim.has_block else None
    max_q = 0.0
    max_p = 0.0
    clipped = 0
    action = np.zeros(8)
    for i in range(1, len(ep)):
        action[:7] = joints[i] - joints[i - 1]
        action[7] = 1.0 if closed[i] else -1.0
        _, _, _, _, info = env.step_interval(action, t[i] - t[i - 1], on_physics_step=on_physics_step)
        clipped += int(info["clipped"])
        max_q = max(max_q, float(np.max(np.abs(sim.joints() - joints[i]))))
        max_p = max(max_p, float(np.linalg.norm(sim.grip_pos() - fk[i])))
    if settle > 0:
        action[:7] = 0.0
        _, _, _, _, info = env.step_interval(action, settle, on_physics_step=on_physics_step)
    tr = env.tracker
    goal: Any = sim.scene["goal_pos"].tolist() if sim.has_block else sim.scene["waypoints"].tolist()
    wp_ok = list(tr.waypoint_detail().reached) if ep.task == "reach3" else []
    return ReplayResult(
        episode=ep.id, task=ep.task, judge="ardemo", success=bool(tr.episode_success()), final_distance=float(tr.episode_distance()),
        max_joint_error=max_q, max_grip_error=max_p, duration=ep.duration, n_samples=len(ep), processed=is_processed(ep),
        wall_s=_time.perf_counter() - wall0, waypoint_success=wp_ok, clipped_samples=clipped, block_start=block0, goal=goal,
    )


def judge_episode(ep: Episode, judge: Any = None, settle: float = SETTLE, kinematics: FetchKinematics | None = None) -> ReplayResult:
    """Replay ``ep`` in the stock gymnasium-robotics env of its task and report its verdict.

    ``judge``: a :class:`~ardemo.sim.stock.StockJudge` to reuse (one per task), else one is made.
    The path handed to the stock env is FK of the joints linearly interpolated at its 25 Hz
    control times, i.e. exactly the motion our replay commands.
    """
    _check(ep)
    wall0 = _time.perf_counter()
    kin = kinematics or FetchKinematics()
    judge = judge or StockJudge(ep.task, settle=settle, kinematics=kin)
    t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
    joints = np.asarray(ep.joints, dtype=np.float64)
    # the motion our replay commands, sampled at the stock control times (and at the samples)
    tk = np.union1d(t, np.arange(0.0, t[-1], STOCK_DT / 2))
    qk = np.stack([np.interp(tk, t, joints[:, j]) for j in range(7)], axis=1)
    pk = kin.fk_many(qk)[0]
    fine = _Resampled(ep, tk, pk)
    arrivals = None
    if ep.task == "reach3":
        wps = np.asarray(ep.scene.get("waypoints"), dtype=np.float64)
        arrivals = waypoint_arrivals(fine.ee_path, wps)[0]
    out = judge.judge(fine.episode, path=fine.ee_path, arrivals=arrivals)
    return ReplayResult(
        episode=ep.id, task=ep.task, judge="gymnasium", success=out.success, final_distance=out.final_distance,
        max_joint_error=float("nan"), max_grip_error=out.max_grip_error, duration=ep.duration, n_samples=len(ep),
        processed=is_processed(ep), wall_s=_time.perf_counter() - wall0, waypoint_success=out.waypoint_success,
        block_start=None if out.block_start is None else out.block_start.tolist(),
        goal=None if out.goal is None else np.asarray(out.goal).tolist(),
    )


class _Resampled:
    """An episode resampled at times ``tk`` (joint path interpolated, gripper held)."""

    def __init__(self, ep: Episode, tk: NDArray[np.float64], ee_path: NDArray[np.float64]) -> None:
        t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
        idx = np.clip(np.searchsorted(t, tk + 1e-12, side="right") - 1, 0, len(t) - 1)
        self.ee_path = ee_path
        n = len(tk)
        self.episode = Episode(
            meta=ep.meta, time=tk, ee_pos=ee_path, ee_quat=np.tile([1.0, 0, 0, 0], (n, 1)),
            joints=np.stack([np.interp(tk, t, ep.joints[:, j]) for j in range(7)], axis=1),
            gripper=np.asarray(ep.gripper)[idx], pinch=np.full(n, np.nan, dtype=np.float32),
            tracked=np.ones(n, dtype=bool), ik_error=np.zeros(n, dtype=np.float32), scene=ep.scene,
        )


class JudgeKit:
    """The sims one process needs to judge episodes, made on first use and reused: one
    :class:`FetchJointEnv` and one stock judge per task, one kinematics model. Close it when done."""

    def __init__(self) -> None:
        self.kin = FetchKinematics()
        self._envs: dict[str, FetchJointEnv] = {}
        self._stock: dict[str, StockJudge] = {}

    def judge(self, ep: Episode, judges: Iterable[str] = JUDGES) -> list[ReplayResult]:
        """Replay ``ep`` with each of ``judges`` (``ardemo``, ``gymnasium``), in that order."""
        check_task(ep.task)
        out: list[ReplayResult] = []
        for j in judges:
            if j == "ardemo":
                env = self._envs.get(ep.task) or self._envs.setdefault(ep.task, FetchJointEnv(ep.task))
                out.append(replay_episode(ep, env=env, kinematics=self.kin))
            elif j == "gymnasium":
                if ep.task not in self._stock:
                    self._stock[ep.task] = StockJudge(ep.task, kinematics=self.kin)
                out.append(judge_episode(ep, judge=self._stock[ep.task], kinematics=self.kin))
            else:
                raise ArdemoError(f"unknown judge {j!r}; use ardemo, gymnasium or both.")
        return out

    def close(self) -> None:
        """Close every sim it made."""
        for e in self._envs.values():
            e.close()
        for s in self._stock.values():
            s.close()
        self._envs.clear()
        self._stock.clear()


def summarize(results: Iterable[ReplayResult]) -> list[dict[str, Any]]:
    """Per (task, judge): episodes, successes, success rate, mean final distance (m)."""
    groups: dict[tuple[str, str], list[ReplayResult]] = {}
    for r in results:
        groups.setdefault((r.task, r.judge), []).append(r)
    rows = []
    for (task, judge), rs in sorted(groups.items()):
        rows.append({
            "task": task, "judge": judge, "episodes": len(rs), "successes": sum(r.success for r in rs),
            "success_rate": sum(r.success for r in rs) / len(rs),
            "mean_final_distance": float(np.mean([r.final_distance for r in rs])),
        })
    return rows
