"""Typed errors of the live server (every one is an :class:`~ardemo.errors.ArdemoError`).

Handlers catch these by type; nothing catches a bare ``ValueError``. Each error is picklable with
its message and attributes, so an error raised in a capture worker process arrives on the event
loop as the same class (see ``workers.py``).
"""

from __future__ import annotations

from ..errors import ArdemoError


class ServerError(ArdemoError):
    """Base of the server's own errors."""


class CaptureFailed(ServerError):
    """Retargeting or IK raised on a frame or goal (e.g. the solver found no solution). The frame
    is answered with an error reply (``capture_error``); the session goes on."""


class SessionLost(ServerError):
    """A session's worker process exited; its connection cannot go on (its take is recovered as
    incomplete from the journal)."""


class NoSuchClient(ServerError):
    """A console named a session that is not connected, or several are and none was named."""


class RecordError(ServerError):
    """A record action that does not fit the take's state (start while recording, stop when idle)."""


class CalibrationRejected(ServerError):
    """A calibration the server refuses: not rigid, not finite, or implausibly far (> 100 m)."""


class AccessDenied(ServerError):
    """A request without the pairing token, from a foreign Origin or for a foreign Host."""
