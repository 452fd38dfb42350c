"""One open :class:`~ardemo.dataset.Dataset` per folder per process, for jobs that fan out.

A job function that runs in a worker process (``ardemo.run``) gets the dataset's path, not the
open object (which holds a SQLite connection and does not pickle). Opening a dataset runs
``recover()`` over its folder, so a worker opens each folder once and keeps it for the items
that follow; the store is multi-process safe, so many workers write into one dataset at once.
"""

from __future__ import annotations

import os
from pathlib import Path

from .store import Dataset

_OPEN: dict[tuple[int, str], Dataset] = {}
"""(pid, resolved path) -> the dataset this process opened (a forked child never reuses its
parent's connection: the pid is part of the key)."""


def dataset_in_worker(path: str | os.PathLike[str], create: bool = False, robot: str = "fetch") -> Dataset:
    """The dataset at ``path``, opened once per process (``create``: open or create it)."""
    key = (os.getpid(), str(Path(path).resolve()))
    ds = _OPEN.get(key)
    if ds is None or getattr(ds._catalog, "_db", None) is None:
        ds = Dataset.open_or_create(path, robot=robot) if create else Dataset.open(path)
        _OPEN[key] = ds
    return ds
