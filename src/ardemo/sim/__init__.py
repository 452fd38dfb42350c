"""sim: the simulated Fetch (MuJoCo), gymnasium envs, replay, the stock-env judge and videos.

Importing this package registers ``ardemo/FetchJointReach3-v0``, ``ardemo/FetchJointPush-v0`` and
``ardemo/FetchJointPickPlace-v0`` with gymnasium (once). ``gymnasium_robotics`` is imported only
when the stock judge is first used, quietly (see :mod:`ardemo.sim.stock`).

The modules form a DAG, lowest first (no import inside a function hides an arrow): ``scene``;
``criteria`` (success bookkeeping, ordered waypoint arrivals) and ``render`` (offscreen
renderer); ``stock`` (the gymnasium-robotics judge) and ``env`` (the gymnasium envs); ``replay``
(one episode, both judges); ``observe`` (the block's pose during a replay: the re-aiming
demonstrator's eyes); ``video``; ``batch`` (whole datasets). ``scripted`` needs only
``scene``.
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; read when mujoco is imported

from .batch import ReplayFailure, ReplayJob, replay_dataset  # noqa: E402
from .criteria import waypoint_arrivals  # noqa: E402
from .env import ENV_IDS, FetchJointEnv, register_envs  # noqa: E402
from .replay import JUDGES, JudgeKit, ReplayResult, judge_episode, replay_episode, summarize  # noqa: E402
from .scene import TASKS, FetchSim, SimParams  # noqa: E402
from .video import render_episode_video  # noqa: E402

register_envs()


__all__ = [
    "ENV_IDS", "JUDGES", "TASKS", "FetchJointEnv", "FetchSim", "JudgeKit", "ReplayFailure", "ReplayJob", "ReplayResult", "SimParams", "judge_episode",
    "register_envs", "render_episode_video", "replay_dataset", "replay_episode", "summarize", "waypoint_arrivals",
]
