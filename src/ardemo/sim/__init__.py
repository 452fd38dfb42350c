"""sim: the simulated Fetch (MuJoCo), gymnasium envs, replay, the stock-env judge and videos.

Importing this package registers ``ardemo/FetchJointReach3-v0``, ``ardemo/FetchJointPush-v0`` and
``ardemo/FetchJointPickPlace-v0`` with gymnasium (once). ``gymnasium_robotics`` is imported only
when the stock judge is first used, quietly (see :mod:`ardemo.sim.stock`).
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; read when mujoco is imported

from .env import ENV_IDS, FetchJointEnv, register_envs  # noqa: E402
from .replay import JUDGES, JudgeKit, ReplayFailure, ReplayJob, ReplayResult, judge_episode, replay_dataset, replay_episode, summarize, waypoint_arrivals  # noqa: E402
from .scene import TASKS, FetchSim, SimParams  # noqa: E402

register_envs()


def render_episode_video(*args, **kwargs):  # noqa: ANN002, ANN003 - thin lazy wrapper
    """See :func:`ardemo.sim.video.render_episode_video` (imported on first use)."""
    from .video import render_episode_video as _render

    return _render(*args, **kwargs)


__all__ = [
    "ENV_IDS", "JUDGES", "TASKS", "FetchJointEnv", "FetchSim", "JudgeKit", "ReplayFailure", "ReplayJob", "ReplayResult", "SimParams", "judge_episode",
    "register_envs", "render_episode_video", "replay_dataset", "replay_episode", "summarize", "waypoint_arrivals",
]
