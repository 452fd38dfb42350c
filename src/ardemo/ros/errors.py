"""Typed errors of the real-robot room (each carries one sentence for the CLI)."""

from __future__ import annotations

from ..errors import ArdemoError


class RosError(ArdemoError):
    """Something about ROS went wrong: no master, a missing topic or action server, a timeout."""


class RosMissingError(RosError):
    """rospy / actionlib / genpy are not importable (ROS is not installed or not on the path)."""


class CheckFailed(ArdemoError):
    """The safety check refused a trajectory; ``reasons`` holds one sentence per problem."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("the safety check refused the trajectory: " + "; ".join(self.reasons))


class InterlockError(RosError):
    """Without ``--real`` the robot did not declare itself simulated."""


class GoalFailed(RosError):
    """An action goal ended other than SUCCEEDED (``state``, ``error_code`` and text kept)."""

    def __init__(self, what: str, state: str, error_code: int | None = None, text: str = "") -> None:
        self.what, self.state, self.error_code, self.text = what, state, error_code, text
        code = f" (error code {error_code})" if error_code is not None else ""
        super().__init__(f"the {what} goal ended {state}{code}{': ' + text if text else ''}.")


class Interrupted(RosError):
    """The replay was interrupted (Ctrl-C) and the arm was sent a stop."""
