"""Gymnasium environments of the joint-driven Fetch: ``ardemo/FetchJoint{Reach3,Push,PickPlace}-v0``.

Observation (a ``Dict``; positions in the robot base frame, metres; quaternions w, x, y, z):

    ============== ========= ===============================================================
    key            shape     meaning
    ============== ========= ===============================================================
    ``joints``     (7,)      arm joints (rad, ``ARM_JOINTS`` order; rolls bounded at +-4 pi)
    ``gripper``    (1,)      finger opening: sum of the two finger joints (m; 0 closed, 0.1 open)
    ``grip_pos``   (3,)      grip point (``robot0:grip``)
    ``block_pos``  (3,)      push, pick_place: block centre
    ``block_quat`` (4,)      push, pick_place: block orientation
    ``goal``       (3,)      push, pick_place: block goal; reach3: the next waypoint to reach
    ``waypoints``  (3, 3)    reach3: all waypoints in order
    ``reached``    MultiBinary(3) reach3: which waypoints were reached (in order) so far
    ============== ========= ===============================================================

Positions are bounded at +-5 m (finite bounds keep ``check_env`` quiet).

Action: ``Box(8)``: ``a[:7]`` = change of the arm joint target (rad) over one control period,
bounded by the Fetch velocity limits x ``control_dt``; ``a[7]`` = gripper, > 0 closes (as
``/gripper`` = 1), <= 0 opens. The joint target integrates the deltas (``q*_{k+1} = q*_k + a``,
clipped to the joint limits), so replaying the deltas of a recorded ``/joints`` reproduces the
recorded path exactly; within a period the target moves linearly (see :class:`FetchSim`).

``reset(options={"scene": {...}, "joints": q0})`` reproduces a recorded scene (episode ``/scene``
keys) and start configuration; without a scene one is sampled from the seed with the task's
sampler; without joints the arm starts at ``HOME_JOINTS``. The gripper starts open (push: closed
if ``options["gripper_closed"]``).

``info``: ``is_success`` (the task's criterion on the current state: reach3 all waypoints reached
in order so far, within 2 cm; push/pick_place block within 5 cm of the goal now), ``distance`` (push/pick_place: block to goal;
reach3: grip to the next waypoint), ``grasped`` (both fingers touch the block), ``clipped`` (the
last joint delta exceeded the velocity limits and was cut).
Reward: sparse, 0 on success else -1 (like the stock envs). Episodes never terminate on their
own; the registered ids add a TimeLimit of 500 steps (20 s).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from ..robot.fetch import HOME_JOINTS, joint_limits_array, velocity_limits_array
from . import criteria
from .render import SceneRenderer
from .scene import FINGER_OPEN, N_WAYPOINTS, FetchSim, SimParams, check_task

ENV_IDS: dict[str, str] = {
    "reach3": "ardemo/FetchJointReach3-v0",
    "push": "ardemo/FetchJointPush-v0",
    "pick_place": "ardemo/FetchJointPickPlace-v0",
}
CONTROL_DT = 0.04
"""Default control period (s), the stock envs' 25 Hz."""
MAX_EPISODE_STEPS = 500
POSITION_BOUND = 5.0
"""m: bound of the position observations (the scene is about 1.5 m across)."""
CONTINUOUS_JOINT_BOUND = 4 * np.pi
"""rad: observation bound of the continuous (roll) joints, two turns either way."""


class FetchJointEnv(gym.Env):
    """The joint-driven Fetch in the stock world for one task (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str,
        control_dt: float = CONTROL_DT,
        params: SimParams = SimParams(),
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        super().__init__()
        self.task = check_task(task)
        self.control_dt = float(control_dt)
        self.sim = FetchSim(task, params)
        self.render_mode = render_mode
        self._size = (int(width), int(height))
        self._renderer: Any = None
        self.vmax = velocity_limits_array()
        lo, hi = joint_limits_array()
        f64 = np.float64
        jlo = np.where(np.isfinite(lo), lo, -CONTINUOUS_JOINT_BOUND)
        jhi = np.where(np.isfinite(hi), hi, CONTINUOUS_JOINT_BOUND)
        pos = lambda *shape: spaces.Box(-POSITION_BOUND, POSITION_BOUND, shape, dtype=f64)  # noqa: E731
        obs: dict[str, spaces.Space] = {
            "joints": spaces.Box(jlo, jhi, dtype=f64),
            "gripper": spaces.Box(0.0, 2 * FINGER_OPEN + 1e-3, (1,), dtype=f64),
            "grip_pos": pos(3),
        }
        if self.sim.has_block:
            obs.update(block_pos=pos(3), block_quat=spaces.Box(-1.0, 1.0, (4,), dtype=f64), goal=pos(3))
        else:
            obs.update(goal=pos(3), waypoints=pos(N_WAYPOINTS, 3), reached=spaces.MultiBinary(N_WAYPOINTS))
        self.observation_space = spaces.Dict(obs)
        bound = np.concatenate([self.vmax * self.control_dt, [1.0]]).astype(np.float32)
        self.action_space = spaces.Box(-bound, bound, dtype=np.float32)
        self.tracker = criteria.Tracker(task)
        self._closed = False
        self._clipped = False

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        scene = options.get("scene")
        if scene is None:
            scene = criteria.sample_scene(self.task, self.np_random)
        joints = np.asarray(options.get("joints", HOME_JOINTS), dtype=np.float64)
        self._closed = bool(options.get("gripper_closed", False))
        self._clipped = False
        self.sim.reset(joints, scene, gripper_closed=self._closed)
        self.tracker.reset(self.sim.scene)
        self.tracker.gripper_command(self.sim, self._closed)
        self.tracker.update(self.sim)
        return self._obs(), self._info()

    def step(self, action):
        return self.step_interval(action, self.control_dt)

    def step_interval(self, action, dt: float, on_physics_step: Callable[[FetchSim], None] | None = None):
        """Like :meth:`step` but over ``dt`` seconds (replay of variable-rate episodes); the joint
        delta is bounded by the velocity limits x ``dt``. ``on_physics_step`` is called after
        every physics step (e.g. to render video frames)."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (8,) or not np.all(np.isfinite(a)):
            raise ValueError("action must be 8 finite numbers: 7 joint deltas (rad) and the gripper command")
        dt = float(dt)
        if not dt > 0:
            raise ValueError("dt must be positive")
        bound = self.vmax * dt * (1.0 + 1e-9)
        delta = np.clip(a[:7], -bound, bound)
        self._clipped = bool(np.any(delta != a[:7]))
        closed = bool(a[7] > 0)
        self.tracker.gripper_command(self.sim, closed)
        self._closed = closed

        def physics_step(sim: FetchSim) -> None:
            self.tracker.observe(sim)
            if on_physics_step is not None:
                on_physics_step(sim)

        self.sim.advance(dt, self.sim.target + delta, closed, on_step=physics_step)
        self.tracker.update(self.sim)
        info = self._info()
        reward = 0.0 if info["is_success"] else -1.0
        return self._obs(), reward, False, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = SceneRenderer(self.sim.model, *self._size)
        return self._renderer.render(self.sim.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -------------------------------------------------------------------------------
    def _obs(self) -> dict[str, NDArray]:
        s = self.sim
        o: dict[str, NDArray] = {
            "joints": s.joints(),
            "gripper": np.clip(np.array([s.fingers().sum()]), 0.0, 2 * FINGER_OPEN + 1e-3),
            "grip_pos": s.grip_pos(),
        }
        if s.has_block:
            o.update(block_pos=s.block_pos(), block_quat=s.block_quat(), goal=s.scene["goal_pos"].copy())
        else:
            wps = s.scene["waypoints"]
            o.update(
                goal=wps[min(self.tracker.n_reached, N_WAYPOINTS - 1)].copy(),
                waypoints=wps.copy(),
                reached=np.array([i < self.tracker.n_reached for i in range(N_WAYPOINTS)], dtype=np.int8),
            )
        return o

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": bool(self.tracker.success_now()),
            "distance": float(self.tracker.distance()),
            "grasped": bool(self.sim.block_grasped()),
            "clipped": self._clipped,
        }


def register_envs() -> None:
    """Register the three ``ardemo/FetchJoint*-v0`` ids with gymnasium (idempotent)."""
    for task, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point="ardemo.sim.env:FetchJointEnv", kwargs={"task": task}, max_episode_steps=MAX_EPISODE_STEPS)
