"""Errors of the demonstrator room."""

from ..errors import ArdemoError


class DemonstratorError(ArdemoError):
    """A demonstrator option that does not apply (e.g. re-aiming for a task without a block to
    watch) or a closed-loop demonstration without the observer it needs (one sentence)."""
