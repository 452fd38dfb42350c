"""Export a dataset as ROS1 bags or ROS1 MCAP files: ``OUT/<episode id>.bag`` / ``.mcap``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..dataset import Dataset
from .bagfile import write_bag
from .common import ExportResult, prepare_output, select_episodes
from .mcapfile import write_mcap

_WRITERS = {"rosbag": (write_bag, ".bag"), "mcap": (write_mcap, ".mcap")}


def export_ros(
    ds: Dataset, fmt: str, out: Path, *, accepted_only: bool = False, task: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ExportResult:
    """Write one file per selected episode into the folder ``out`` (``fmt``: rosbag or mcap)."""
    write, suffix = _WRITERS[fmt]
    ids, skipped = select_episodes(ds, accepted_only, task)
    out = prepare_output(Path(out), folder=True)
    result = ExportResult(format=fmt, path=out, skipped=skipped)
    for k, eid in enumerate(ids):
        path = out / f"{eid}{suffix}"
        result.samples.append(write(ds.load(eid), path))
        result.files.append(path)
        result.episodes.append(eid)
        if progress is not None:
            progress(k + 1, len(ids))
    return result
