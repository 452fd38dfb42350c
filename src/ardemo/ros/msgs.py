"""control_msgs' two action types, built at run time from their ROS1 message text (genpy).

Debian bookworm packages rospy, actionlib and the common message packages but not control_msgs,
so ``FollowJointTrajectory`` and ``GripperCommand`` (goal, result, feedback and the actionlib
wrappers ``...ActionGoal`` / ``...ActionResult`` / ``...ActionFeedback`` / ``...Action``) are
generated here from the ROS1 definitions (control_msgs 1.5, ROS Noetic) with ``genpy.dynamic``,
exactly as ``genaction`` would write them. A real controller accepts a goal only when the MD5 sum
matches its own, so the test suite checks these sums against the ones real ROS1 publishes
(``FollowJointTrajectoryAction`` = ``bc4f9b743838566551c0390c65f1a248``).

The messages they depend on (``std_msgs/Header``, ``actionlib_msgs/GoalID``/``GoalStatus``,
``trajectory_msgs/JointTrajectory``/``JointTrajectoryPoint``) are taken from the installed ROS
packages' own text, so the generated classes agree with the rest of the system.
"""

from __future__ import annotations

import functools
import re
from types import SimpleNamespace
from typing import Any

from ._import import require_genpy

SEPARATOR = "=" * 80
"""The line between definitions in a full message text (as in bag files and ``_full_text``)."""

# The control_msgs definitions (ROS1, control_msgs 1.5.x), comments dropped (they do not enter the MD5).
CONTROL_MSGS: dict[str, str] = {
    "control_msgs/JointTolerance": "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n",
    "control_msgs/GripperCommand": "float64 position\nfloat64 max_effort\n",
    "control_msgs/FollowJointTrajectoryGoal": (
        "trajectory_msgs/JointTrajectory trajectory\nJointTolerance[] path_tolerance\n"
        "JointTolerance[] goal_tolerance\nduration goal_time_tolerance\n"
    ),
    "control_msgs/FollowJointTrajectoryResult": (
        "int32 error_code\nint32 SUCCESSFUL = 0\nint32 INVALID_GOAL = -1\nint32 INVALID_JOINTS = -2\n"
        "int32 OLD_HEADER_TIMESTAMP = -3\nint32 PATH_TOLERANCE_VIOLATED = -4\nint32 GOAL_TOLERANCE_VIOLATED = -5\n"
        "string error_string\n"
    ),
    "control_msgs/FollowJointTrajectoryFeedback": (
        "Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\n"
        "trajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\n"
    ),
    "control_msgs/GripperCommandGoal": "GripperCommand command\n",
    "control_msgs/GripperCommandResult": "float64 position\nfloat64 effort\nbool stalled\nbool reached_goal\n",
    "control_msgs/GripperCommandFeedback": "float64 position\nfloat64 effort\nbool stalled\nbool reached_goal\n",
}
ACTIONS = ("control_msgs/FollowJointTrajectory", "control_msgs/GripperCommand")

# FollowJointTrajectoryResult error codes (as robot_controllers sets them)
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5


def _action_wrappers(action: str) -> dict[str, str]:
    """The four actionlib wrapper definitions genaction writes for ``action`` (``pkg/Name``)."""
    return {
        f"{action}ActionGoal": f"Header header\nactionlib_msgs/GoalID goal_id\n{action}Goal goal\n",
        f"{action}ActionResult": f"Header header\nactionlib_msgs/GoalStatus status\n{action}Result result\n",
        f"{action}ActionFeedback": f"Header header\nactionlib_msgs/GoalStatus status\n{action}Feedback feedback\n",
        f"{action}Action": (
            f"{action}ActionGoal action_goal\n{action}ActionResult action_result\n{action}ActionFeedback action_feedback\n"
        ),
    }


def _installed_definition(msg_type: str) -> str:
    """The own definition (first block of ``_full_text``) of an installed ROS message type."""
    import importlib

    pkg, name = msg_type.split("/")
    cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
    return cls._full_text.split("\n" + SEPARATOR + "\n")[0]


_BUILTINS = {
    "bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32", "float64",
    "string", "time", "duration", "byte", "char",
}


def _field_types(text: str, package: str) -> list[str]:
    """Full names of the message types the fields of ``text`` use (constants and builtins skipped)."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:
            continue
        base = re.sub(r"\[\d*\]$", "", line.split()[0])
        if base in _BUILTINS:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        elif "/" not in base:
            base = f"{package}/{base}"
        out.append(base)
    return out


def definitions() -> dict[str, str]:
    """Every definition needed for the two actions: control_msgs' own and the wrappers."""
    defs = dict(CONTROL_MSGS)
    for action in ACTIONS:
        defs.update(_action_wrappers(action))
    return defs


def full_text(msg_type: str, defs: dict[str, str] | None = None) -> str:
    """The full text of ``msg_type``: its definition, then every dependency once (depth first),
    each after a separator line and ``MSG: pkg/Type`` (the form genpy and rosbag read)."""
    defs = definitions() if defs is None else defs
    texts: dict[str, str] = {}

    def text_of(t: str) -> str:
        if t not in texts:
            texts[t] = defs[t] if t in defs else _installed_definition(t)
        return texts[t]

    order: list[str] = []

    def visit(t: str) -> None:
        for dep in _field_types(text_of(t), t.split("/")[0]):
            if dep not in order:
                order.append(dep)
                visit(dep)

    visit(msg_type)
    parts = [text_of(msg_type).rstrip("\n")]
    for dep in order:
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{text_of(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@functools.lru_cache(maxsize=None)
def _generate(action: str) -> dict[str, Any]:
    genpy, _ = require_genpy()
    import genpy.dynamic

    return genpy.dynamic.generate_dynamic(f"{action}Action", full_text(f"{action}Action"))


def control_msgs() -> SimpleNamespace:
    """The generated classes, by their short names: ``FollowJointTrajectoryAction``,
    ``FollowJointTrajectoryGoal``, ``...Result``, ``...Feedback``, ``...ActionGoal`` …,
    ``GripperCommandAction`` …, ``GripperCommand``, ``JointTolerance``, and the
    ``JointTrajectory`` / ``JointTrajectoryPoint`` classes the goals are made of.

    Generated once per process (genpy writes and imports a temporary module)."""
    ns: dict[str, Any] = {}
    for action in ACTIONS:
        for full, cls in _generate(action).items():
            ns.setdefault(full.split("/")[1], cls)
    return SimpleNamespace(**ns)
