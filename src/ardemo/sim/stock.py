"""The independent judge: replay an episode in the stock gymnasium-robotics Fetch envs.

``FetchReach-v4``, ``FetchPush-v4`` and ``FetchPickAndPlace-v4`` (gymnasium-robotics 1.4.2) move
the gripper with a mocap weld, 4-D actions: an end-effector position delta of ``0.05 * a`` m per
0.04 s env step (``a`` in [-1, 1]^3) and a gripper command (+1 open, -1 close; FetchPush blocks
the fingers closed). None of our code runs inside them, so their ``info["is_success"]`` is a
second opinion on a demonstration.

How an episode is converted (see docs/replay.md):
    * the end-effector path is FK of ``/joints`` (grip site, base frame): the motion the robot
      would actually make. ``/ee_pos`` is the retargeted hand target, which may be unreachable or
      noisier; the joints are what both judges replay;
    * the path is resampled (linear interpolation) at the env's 25 Hz control rate and the
      gripper sampled at the same times (zero-order hold);
    * the loop is closed on the env's observed grip position: ``a = clip((p*(t+dt) - p_obs) /
      0.05, -1, 1)``, so the weld's lag does not accumulate;
    * before t = 0 the gripper is brought (open, up first, then across, then down) from the env's
      reset pose to the episode's first grip position; after the last sample the env is stepped
      ``settle`` seconds with zero motion so a released block lands;
    * push and pick_place: after reset the block (``object0:joint``) and the goal are set to the
      episode's ``/scene`` (base frame + ``BASE_POS_IN_STOCK_WORLD``); success is the env's
      ``info["is_success"]`` (block within 5 cm of the goal) at the end; pick_place: at the last
      release (the last env step before the gripper opens) and, for a goal on the table, also at
      the end (an air goal's released block falls; see :mod:`ardemo.sim.criteria`);
    * reach3: each waypoint is a FetchReach goal in turn: the goal is set at the start of its
      segment and ``info["is_success"]`` (grip within 5 cm) is read at the arrival step (the
      ordered closest approach of the path, :func:`~ardemo.sim.criteria.waypoint_arrivals`); the
      episode succeeds when all three do.

Importing ``gymnasium_robotics`` prints an unrelated notice about the Adroit envs on stderr and
registers ~100 envs; :func:`import_gymnasium_robotics` does it once, lazily, with stdout, stderr
and warnings swallowed during the import only.
"""

from __future__ import annotations

import contextlib
import io
import time as _time
import warnings
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..errors import ArdemoError
from ..robot.fetch import BASE_POS_IN_STOCK_WORLD
from ..robot.kinematics import FetchKinematics
from .criteria import goal_on_table, waypoint_arrivals
from .scene import check_task

STOCK_ENV_IDS: dict[str, str] = {"reach3": "FetchReach-v4", "push": "FetchPush-v4", "pick_place": "FetchPickAndPlace-v4"}
STOCK_DT = 0.04
"""Control period of the stock envs (20 substeps of 2 ms), s."""
STOCK_MAX_STEP = 0.05
"""The stock action's position scale: metres per env step at |a| = 1."""
STOCK_THRESHOLD = 0.05
"""The stock envs' success distance (m)."""
MAX_EPISODE_STEPS = 1_000_000
"""Replaces the stock 50-step TimeLimit."""


def import_gymnasium_robotics() -> ModuleType:
    """Import ``gymnasium_robotics`` quietly (its Adroit notice and warnings swallowed) and make
    sure its envs are registered with gymnasium. Safe to call many times."""
    import sys

    mod = sys.modules.get("gymnasium_robotics")
    if mod is None:
        sink = io.StringIO()
        with contextlib.redirect_stderr(sink), contextlib.redirect_stdout(sink), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                import gymnasium_robotics as mod  # noqa: PLC0415 - lazy on purpose
            except ImportError as exc:  # pragma: no cover - hard dependency
                raise ArdemoError("gymnasium-robotics is not installed; run `pip install gymnasium-robotics==1.4.2`.") from exc
    import gymnasium as gym

    if "FetchPush-v4" not in gym.registry:  # pragma: no cover - the import registers them
        gym.register_envs(mod)
    return mod


def make_stock_env(task: str) -> Any:
    """The stock env that judges ``task``, without the 50-step time limit."""
    import gymnasium as gym

    import_gymnasium_robotics()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(STOCK_ENV_IDS[check_task(task)], max_episode_steps=MAX_EPISODE_STEPS)


@dataclass
class StockOutcome:
    """What the stock env said about one episode (positions in the robot base frame).

    Attributes:
        success: the env's ``info["is_success"]`` (reach3: all waypoints at their arrivals).
        final_distance: push/pick_place: block to goal at the end; reach3: the largest
            grip-to-waypoint distance at the arrivals (m).
        waypoint_success: reach3 only: the env's verdict at each arrival.
        max_grip_error: largest distance between the env's grip and the planned path (m).
        steps: env steps taken (approach, episode, settle).
        sim_time: simulated seconds of the episode part (excluding the approach).
        wall_s: wall-clock seconds.
        block_start: block position in the env right after it was placed (push/pick_place).
        goal: the env's goal(s) in the base frame.
    """

    success: bool
    final_distance: float
    waypoint_success: list[bool] = field(default_factory=list)
    max_grip_error: float = 0.0
    steps: int = 0
    sim_time: float = 0.0
    wall_s: float = 0.0
    block_start: NDArray[np.float64] | None = None
    goal: NDArray[np.float64] | None = None


class StockJudge:
    """Replays episodes of one task in its stock gymnasium-robotics env (one env, reused)."""

    def __init__(self, task: str, settle: float = 0.5, kinematics: FetchKinematics | None = None) -> None:
        self.task = check_task(task)
        self.env = make_stock_env(task)
        self.u = self.env.unwrapped
        self.settle = float(settle)
        self.kin = kinematics or FetchKinematics()
        self._steps = 0

    def close(self) -> None:
        self.env.close()

    # -- helpers -----------------------------------------------------------------------------
    def _grip(self, obs: dict) -> NDArray[np.float64]:
        return np.asarray(obs["observation"][:3], dtype=np.float64) - BASE_POS_IN_STOCK_WORLD

    def _step(self, obs: dict, target: NDArray[np.float64], grip_cmd: float) -> tuple[dict, dict]:
        delta = (target - self._grip(obs)) / STOCK_MAX_STEP
        action = np.concatenate([np.clip(delta, -1.0, 1.0), [grip_cmd]]).astype(np.float32)
        obs, _, _, _, info = self.env.step(action)
        self._steps += 1
        return obs, info

    def _place(self, ep: Episode) -> tuple[dict, NDArray[np.float64] | None]:
        """Reset the env and put the episode's block and goal in it."""
        obs, _ = self.env.reset(seed=0)
        u = self.u
        block = None
        if self.task in ("push", "pick_place"):
            sc = ep.scene
            if "block_pos" not in sc or "goal_pos" not in sc:
                raise ArdemoError(f"episode {ep.id} has no /scene/block_pos or /scene/goal_pos to place in the stock env.")
            qpos = u._utils.get_joint_qpos(u.model, u.data, "object0:joint").copy()
            qpos[:3] = np.asarray(sc["block_pos"], dtype=np.float64) + BASE_POS_IN_STOCK_WORLD
            qpos[3:7] = np.asarray(sc.get("block_quat", [1.0, 0.0, 0.0, 0.0]), dtype=np.float64)  # MuJoCo is w-first too
            u._utils.set_joint_qpos(u.model, u.data, "object0:joint", qpos)
            u._utils.set_joint_qvel(u.model, u.data, "object0:joint", np.zeros(6))
            u.goal = np.asarray(sc["goal_pos"], dtype=np.float64) + BASE_POS_IN_STOCK_WORLD
            u._mujoco.mj_forward(u.model, u.data)
            obs = u._get_obs()
            block = np.asarray(obs["achieved_goal"], dtype=np.float64) - BASE_POS_IN_STOCK_WORLD
        return obs, block

    def _approach(self, obs: dict, start: NDArray[np.float64], grip_cmd: float, max_time: float = 4.0) -> dict:
        """Bring the grip from the env's reset pose to ``start``: up, across, down (gripper open
        unless the episode starts closed)."""
        p = self._grip(obs)
        top = max(p[2], start[2])
        for wp in (np.array([p[0], p[1], top]), np.array([start[0], start[1], top]), start):
            for _ in range(int(max_time / STOCK_DT / 3)):
                if np.linalg.norm(self._grip(obs) - wp) < 0.002:
                    break
                p = self._grip(obs)
                step = wp - p
                n = np.linalg.norm(step)
                nxt = wp if n <= STOCK_MAX_STEP * 0.8 else p + step / n * STOCK_MAX_STEP * 0.8
                obs, _ = self._step(obs, nxt, grip_cmd)
        return obs

    # -- judging -----------------------------------------------------------------------------
    def judge(self, ep: Episode, path: NDArray[np.float64] | None = None, arrivals: NDArray[np.int64] | None = None) -> StockOutcome:
        """Replay ``ep`` and return the env's verdict.

        Args:
            ep: the episode (its own timing; any number of samples >= 2).
            path: the grip path (N,3) in the base frame; None = FK of ``ep.joints``.
            arrivals: reach3: sample index of the arrival at each waypoint; None = computed.
        """
        if ep.task != self.task:
            raise ArdemoError(f"episode {ep.id} is a {ep.task} episode, not {self.task}.")
        if len(ep) < 2:
            raise ArdemoError(f"episode {ep.id} has fewer than two samples; nothing to replay.")
        wall0 = _time.perf_counter()
        self._steps = 0
        t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
        path = self.kin.fk_many(ep.joints)[0] if path is None else np.asarray(path, dtype=np.float64)
        closed = np.asarray(ep.gripper).astype(bool)
        obs, block0 = self._place(ep)
        grip_cmd = lambda c: -1.0 if c else 1.0  # noqa: E731 - stock: -1 closes, +1 opens
        obs = self._approach(obs, path[0], grip_cmd(closed[0]))

        n_steps = int(np.ceil(t[-1] / STOCK_DT))
        tk = np.minimum(np.arange(1, n_steps + 1) * STOCK_DT, t[-1])
        targets = np.stack([np.interp(tk, t, path[:, i]) for i in range(3)], axis=1)
        # gripper: zero-order hold of the sample at or before the start of each env step
        g_idx = np.clip(np.searchsorted(t, tk - STOCK_DT, side="right") - 1, 0, len(t) - 1)
        grips = closed[g_idx]

        waypoint_ok: list[bool] = []
        dists: list[float] = []
        goals = None
        if self.task == "reach3":
            wps = np.asarray(ep.scene.get("waypoints"), dtype=np.float64)
            if wps.ndim != 2 or wps.shape[1] != 3:
                raise ArdemoError(f"episode {ep.id} has no /scene/waypoints (W, 3).")
            arrivals = waypoint_arrivals(path, wps)[0] if arrivals is None else np.asarray(arrivals)
            arr_step = [int(min(n_steps, max(1, np.ceil((t[a] - 1e-9) / STOCK_DT)))) for a in arrivals]
            goals = wps
            w = 0
            self.u.goal = wps[0] + BASE_POS_IN_STOCK_WORLD
        max_err = 0.0
        release: tuple[bool, float] | None = None  # pick_place: (is_success, distance) at the last release
        info = {"is_success": 0.0}
        prev_closed = bool(closed[0])
        for k in range(n_steps):
            if prev_closed and not grips[k]:
                release = (bool(info["is_success"]), float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
            prev_closed = bool(grips[k])
            obs, info = self._step(obs, targets[k], grip_cmd(grips[k]))
            max_err = max(max_err, float(np.linalg.norm(self._grip(obs) - targets[k])))
            if self.task == "reach3":
                while w < len(arr_step) and k + 1 == arr_step[w]:
                    waypoint_ok.append(bool(info["is_success"]))
                    dists.append(float(np.linalg.norm(obs["achieved_goal"] - self.u.goal)))
                    w += 1
                    if w < len(wps):
                        self.u.goal = wps[w] + BASE_POS_IN_STOCK_WORLD
        if self.task == "reach3":
            while w < len(wps):  # arrivals past the end (should not happen)
                waypoint_ok.append(bool(info["is_success"]))
                dists.append(float(np.linalg.norm(obs["achieved_goal"] - self.u.goal)))
                w += 1
            return StockOutcome(
                success=bool(all(waypoint_ok)), final_distance=float(max(dists)), waypoint_success=waypoint_ok,
                max_grip_error=max_err, steps=self._steps, sim_time=n_steps * STOCK_DT,
                wall_s=_time.perf_counter() - wall0, goal=goals,
            )
        last = targets[-1] if n_steps else path[-1]
        for _ in range(int(round(self.settle / STOCK_DT))):
            obs, info = self._step(obs, last, grip_cmd(closed[-1]))
        final = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        success = bool(info["is_success"])
        if self.task == "pick_place" and release is not None and not closed[-1]:
            # judged at the release (see ardemo.sim.criteria); for a goal on the table also at the end
            on_table = goal_on_table(np.asarray(ep.scene["goal_pos"]))
            success = release[0] and (success or not on_table)
            final = final if on_table else release[1]
        return StockOutcome(
            success=success, final_distance=final, max_grip_error=max_err, steps=self._steps,
            sim_time=n_steps * STOCK_DT, wall_s=_time.perf_counter() - wall0, block_start=block0,
            goal=np.asarray(obs["desired_goal"], dtype=np.float64) - BASE_POS_IN_STOCK_WORLD,
        )
