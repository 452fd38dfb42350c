"""Errors of the export room."""

from ..errors import ArdemoError


class ExportError(ArdemoError):
    """An export could not be made: unknown format, unusable output path, nothing to export."""
