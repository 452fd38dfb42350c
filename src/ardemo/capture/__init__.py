"""capture: the one pipeline from hand frames (or EE poses) to IK joints, feedback and episodes.

It knows no source: headsets, the Unity app and the synthetic demonstrator (``demonstrator.record``)
all feed :class:`CaptureSession` the same way."""

from .session import REACHABLE_POS_TOL, REACHABLE_ROT_TOL, WARN_POS_ERROR, CaptureSession, Feedback

__all__ = ["CaptureSession", "Feedback", "REACHABLE_POS_TOL", "REACHABLE_ROT_TOL", "WARN_POS_ERROR"]
