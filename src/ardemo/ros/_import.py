"""Lazy import of ROS1's Python modules, with one sentence on what to install when they are missing.

ardemo's core never imports ROS; only the ``ros`` room's run-time pieces call :func:`require_ros`.
"""

from __future__ import annotations

from types import ModuleType

from .errors import RosMissingError

INSTALL_HINT = "ROS1 is not importable ({}): run `bash scripts/install_ros.sh` or source a ROS Noetic setup.bash."


def require_ros() -> tuple[ModuleType, ModuleType]:
    """``(rospy, actionlib)``, or a :class:`RosMissingError` saying what to install."""
    try:
        import actionlib
        import rospy
    except ImportError as exc:  # ModuleNotFoundError, or a broken system install
        raise RosMissingError(INSTALL_HINT.format(f"no {exc.name or 'rospy'}")) from None
    return rospy, actionlib


def require_genpy() -> tuple[ModuleType, ModuleType]:
    """``(genpy, genmsg)`` (message generation at run time), or a :class:`RosMissingError`."""
    try:
        import genmsg
        import genpy
        import genpy.dynamic  # noqa: F401
    except ImportError as exc:
        raise RosMissingError(INSTALL_HINT.format(f"no {exc.name or 'genpy'}")) from None
    return genpy, genmsg
