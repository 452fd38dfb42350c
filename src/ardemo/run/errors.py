"""Errors of the executor room. ``run/`` imports nothing of ardemo (DESIGN.md), so these do not
derive from ``ArdemoError``: callers (the CLI) turn :class:`RunError` into one sentence."""

from __future__ import annotations

from typing import Any


class RunError(Exception):
    """An executor could not be started or used (bad --workers, Ray missing or unreachable)."""


class Cancelled(KeyboardInterrupt):
    """Ctrl-C stopped a job. ``outcomes``: those that finished (item order); ``total``: items asked."""

    def __init__(self, outcomes: list[Any], total: int) -> None:
        super().__init__(f"cancelled after {len(outcomes)} of {total} items")
        self.outcomes = outcomes
        self.total = total
