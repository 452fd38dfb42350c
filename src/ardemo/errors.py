"""Typed errors that users can cause. Each carries one clear sentence; the CLI prints it and exits 1."""


class ArdemoError(Exception):
    """Base class of every error a user can cause (bad file, bad argument, malformed message)."""


class DatasetError(ArdemoError):
    """A dataset folder or episode file is missing, malformed, truncated or not ardemo's."""


class CalibrationError(ArdemoError):
    """A calibration could not be computed or loaded (degenerate points, bad file)."""


class TaskError(ArdemoError):
    """An unknown task name or an invalid scene."""


class ProtocolError(ArdemoError):
    """A live-capture message broke the session protocol."""


class IKTargetError(ArdemoError, ValueError):
    """An IK target that is not a pose (NaN, infinite, a zero quaternion). A ``ValueError`` too,
    so that callers written against the earlier bare ``ValueError`` keep working."""
