"""Errors of the generation room."""

from ..errors import ArdemoError


class GenerationError(ArdemoError):
    """A source episode cannot be segmented, or no new scene fits it (one sentence)."""
