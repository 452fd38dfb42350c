"""What every exporter shares: the episodes an export uses, its result, and episode wall-clock times.

Which episodes an export uses follows the verdicts contract (``Dataset.select``): complete
episodes only, rejected ones never, unreviewed ones unless ``accepted_only``.
"""

from __future__ import annotations

import datetime as _dt
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..dataset import Dataset, Episode
from .errors import ExportError


@dataclass
class ExportResult:
    """What an export wrote.

    Attributes:
        format: ``robomimic``, ``lerobot``, ``rosbag`` or ``mcap``.
        path: the file or folder written.
        files: every file written (one per episode for bags and MCAP files).
        episodes: ids of the episodes exported, in order.
        samples: per exported episode: steps (robomimic, LeRobot) or messages (bag, MCAP).
        dropped: episode id -> the reason it was left out (e.g. a failed replay).
        skipped: ``Selection.summary()`` of the episodes the selection left out ("" if none).
    """

    format: str
    path: Path
    files: list[Path] = field(default_factory=list)
    episodes: list[str] = field(default_factory=list)
    samples: list[int] = field(default_factory=list)
    dropped: dict[str, str] = field(default_factory=dict)
    skipped: str = ""


def select_episodes(ds: Dataset, accepted_only: bool = False, task: str | None = None) -> tuple[list[str], str]:
    """The ids an export uses and the summary sentence of what was skipped (may be "").

    Raises :class:`ExportError` when nothing is left to export.
    """
    sel = ds.select(task, accepted_only=accepted_only)
    if not sel.ids:
        why = sel.summary()
        raise ExportError(f"{ds.path} has no episodes to export{' (' + why + ')' if why else ''}")
    return list(sel.ids), sel.summary()


def episode_start_ns(ep: Episode) -> int:
    """Wall-clock time of the episode's first sample, ns since the Unix epoch (from ``created``).

    ``/time`` is seconds since the episode start; ``created`` is the ISO 8601 time the episode was
    begun (UTC when it has no offset).
    """
    try:
        t = _dt.datetime.fromisoformat(ep.meta.created)
    except (TypeError, ValueError):
        raise ExportError(f"episode {ep.id} has no valid 'created' time ({ep.meta.created!r}) to stamp its messages with") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    d = t - _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)  # exact: no float seconds
    return (d.days * 86_400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000


def prepare_output(path: Path, *, folder: bool) -> Path:
    """Check ``path`` can take an export and make its parent (or itself, for a folder output).

    Exports never replace anything: an existing file, or a non-empty folder, is an error (an
    empty folder is fine for folder outputs).
    """
    path = Path(path)
    if path.exists():
        if folder and path.is_dir() and not any(path.iterdir()):
            return path
        raise ExportError(f"{path} already exists; choose another --out or remove it first")
    try:
        (path if folder else path.parent).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ExportError(f"could not write to {path}: {e.strerror or e}") from None
    return path


def atomic_target(path: Path) -> Path:
    """A temporary sibling of ``path`` to write to before :func:`os.replace` puts it in place."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextmanager
def removed_on_failure(path: Path) -> Iterator[None]:
    """If the block raises, remove what the export made at ``path``: a failed export leaves
    nothing half-written. Only a ``path`` that was absent (removed) or an empty folder (emptied)
    is touched; anything else that was there is left alone."""
    path = Path(path)
    existed = path.exists()
    empty_dir = existed and path.is_dir() and not any(path.iterdir())
    try:
        yield
    except BaseException:
        victims = [path] if not existed else list(path.iterdir()) if empty_dir and path.is_dir() else []
        for v in victims:
            if v.is_dir() and not v.is_symlink():
                shutil.rmtree(v, ignore_errors=True)
            else:
                v.unlink(missing_ok=True)
        raise
