"""tasks: the task definitions (reach3, push, pick_place) on the stock Fetch table.

Scene sampling (seeded, reachable with a top-down grasp), the task-level plan of key poses that
the synthetic demonstrator and scripted controllers follow, and success criteria. Everything is
in the robot base frame (``base_link``); the torso lift is held at
:data:`~ardemo.robot.fetch.TORSO_LIFT`. See :mod:`.table` for the workspace constants.
"""

from __future__ import annotations

from ..errors import TaskError
from .base import KEYFRAME_KINDS, KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE, KIND_START, Keyframe, Task, WaypointDetail
from .definitions import PUSH_STYLES, PickPlaceTask, PushTask, Reach3Task

TASK_NAMES: tuple[str, ...] = ("reach3", "push", "pick_place")
"""The task names, in the paper's order."""

_TASKS: dict[str, type[Task]] = {"reach3": Reach3Task, "push": PushTask, "pick_place": PickPlaceTask}


def get_task(name: str, **kwargs) -> Task:
    """A fresh task instance by name (``kwargs`` go to its constructor, e.g. ``ik=``); TaskError
    for an unknown name."""
    cls = _TASKS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise TaskError(f"Unknown task {name!r}; valid tasks are {', '.join(TASK_NAMES)}.")
    return cls(**kwargs)


__all__ = [
    "KEYFRAME_KINDS",
    "KIND_ARRIVAL",
    "KIND_GRASP",
    "KIND_RELEASE",
    "KIND_START",
    "Keyframe",
    "PickPlaceTask",
    "PUSH_STYLES",
    "PushTask",
    "Reach3Task",
    "TASK_NAMES",
    "Task",
    "WaypointDetail",
    "get_task",
]
