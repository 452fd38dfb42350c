"""ros: the real Fetch over ROS1 — safety check, trajectory timing, replay client, sim-fetch.

Importing this package never imports rospy: the check (:mod:`.plan`) is numpy only, and the ROS
pieces (:mod:`.client`, :mod:`.replay`, :mod:`.simfetch`, :mod:`.msgs`) import rospy / actionlib /
genpy when they run, raising :class:`~ardemo.ros.errors.RosMissingError` with what to install
when ROS is missing (``bash scripts/install_ros.sh``).
"""

from __future__ import annotations

from pathlib import Path

from ..dataset.schema import Episode
from ..errors import DatasetError
from .errors import CheckFailed, GoalFailed, InterlockError, Interrupted, RosError, RosMissingError
from .plan import CheckOptions, Plan, parse_joints, plan_episode

__all__ = [
    "CheckFailed", "CheckOptions", "GoalFailed", "InterlockError", "Interrupted", "Plan", "RosError", "RosMissingError",
    "load_episodes", "parse_joints", "plan_episode",
]


def load_episodes(path: str | Path, task: str | None = None) -> list[tuple[Path, Episode]]:
    """The episodes at ``path``: one episode file (``.h5``) or every complete episode of a dataset
    folder (of ``task`` if given), with their files, in catalog order."""
    from ..dataset import Dataset, read_episode

    p = Path(path)
    if p.is_file():
        ep = read_episode(p)
        return [] if task is not None and ep.task != task else [(p, ep)]
    if not p.exists():
        raise DatasetError(f"{p} is neither an episode file nor a dataset folder.")
    ds = Dataset.open(p)
    return [(ds.episode_path(eid), ds.load(eid)) for eid in ds.ids(task=task, complete=True)]
