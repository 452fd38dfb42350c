"""The review room's error: a bad verdict request, rule or quality computation."""

from __future__ import annotations

from ..errors import ArdemoError


class ReviewError(ArdemoError):
    """A review request could not be carried out (unknown episode, bad rule, unreadable file)."""
